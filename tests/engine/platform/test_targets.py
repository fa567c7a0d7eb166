"""The terrain's tilt under the chair, and how fast it changes along the built-in routes.

By hand: a 1:12 ramp is atan(1/12) = 4.764° of pitch. Its foot is a grade step of
G = 1/12 smoothed by a Gaussian of σ = 0.25 m (transition 0.5 m): the grade is G·Φ(s/σ),
changing at up to G/(σ√(2π)) = 0.1330 per metre, so the pitch changes at up to 7.6°/m —
9.1°/s at 1.2 m/s, three times the 3°/s the safety layer allows (the cueing's limiter,
not the terrain, keeps the deck slow). A 2 % cross-slope is atan(0.02) = 1.146° of roll.
"""

from __future__ import annotations

import math

import pytest

from engine.chair import attitude
from engine.platform import TargetParams, TerrainTargets
from engine.platform.targets import route_profile
from engine.scenario import builtin_scenario_names, load_scenario

D = math.radians


class Plane:
    def __init__(self, gx: float, gy: float) -> None:
        self.g = (gx, gy)

    def sample(self, x_m: float, y_m: float) -> tuple[float, float, float, float]:
        return self.g[0] + 0.01 * x_m, self.g[1], 0.01, 1.0


def test_targets_are_the_chairs_exact_attitude() -> None:
    plane = Plane(0.08, -0.03)
    t = TerrainTargets(plane)
    for heading in (0.0, 0.7, 2.0, -2.5):
        t.update(0.0, 0.0, heading)
        att = attitude(0.08, -0.03, math.cos(heading), math.sin(heading))
        assert t.pitch_rad == pytest.approx(math.asin(att.sin_pitch), abs=1e-15)
        assert t.roll_rad == pytest.approx(math.asin(att.sin_roll), abs=1e-15)


def test_from_chair_is_the_same_attitude_without_a_second_sample() -> None:
    t = TerrainTargets(Plane(0.08, -0.03))
    assert not t.samples_ahead
    att = attitude(0.08, -0.03, math.cos(0.7), math.sin(0.7))
    t.from_chair(att.sin_pitch, att.sin_roll)
    pitch, roll = t.pitch_rad, t.roll_rad
    t.update(0.0, 0.0, 0.7)
    assert (pitch, roll) == pytest.approx((t.pitch_rad, t.roll_rad), abs=1e-15)


def test_preview_samples_ahead_along_the_heading() -> None:
    plane = Plane(0.0, 0.0)  # dz/dx = 0.01 x: the slope grows by 0.01 per metre east
    t = TerrainTargets(plane, TargetParams(preview_s=0.5, preview_max_m=1.0))
    t.update(2.0, 0.0, 0.0, 1.2)  # 0.6 m ahead: sampled at x = 2.6
    assert t.pitch_rad == pytest.approx(math.atan(0.026), abs=1e-12)
    t.update(2.0, 0.0, 0.0, 4.0)  # capped at 1 m ahead
    assert t.pitch_rad == pytest.approx(math.atan(0.03), abs=1e-12)
    assert TargetParams().preview_s == 0.0  # off by default: at the chair's pose


def test_ramp_profile_by_hand() -> None:
    sc = load_scenario("ramp_1in12")
    prof = route_profile(sc.terrain, sc.route_xy_m)
    assert math.degrees(prof.max_abs_pitch_rad) == pytest.approx(4.764, abs=0.01)
    assert prof.max_abs_roll_rad < D(0.01)
    per_m = (1.0 / 12.0) / (0.25 * math.sqrt(2.0 * math.pi))  # 0.1330 /m
    assert prof.max_pitch_rate_rad_per_m == pytest.approx(per_m, rel=0.05)
    assert math.degrees(prof.max_rate_radps(1.2)) == pytest.approx(9.1, abs=0.5)


def test_cross_slope_profile() -> None:
    sc = load_scenario("cross_slope_2pct")
    prof = route_profile(sc.terrain, sc.route_xy_m)
    assert math.degrees(prof.max_abs_roll_rad) == pytest.approx(1.146, abs=0.01)


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_every_builtin_route_is_within_the_platform_but_not_slow(name: str) -> None:
    sc = load_scenario(name)
    prof = route_profile(sc.terrain, sc.route_xy_m)
    # Along their routes the built-ins stay well inside the cueing's 9.5°.
    assert max(prof.max_abs_pitch_rad, prof.max_abs_roll_rad) < D(5.0)
    # Continuous (smoothed) but not slow: bounded by the hand figure for the steepest step.
    assert prof.max_pitch_rate_rad_per_m < 0.14 and prof.max_roll_rate_rad_per_m < 0.14
