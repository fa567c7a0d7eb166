"""Motion cueing: tilt coordination, its rate limits, washout, clipping, the limiter.

By hand: a sustained forward acceleration of 0.3 m/s² is shown, once the two low-pass
poles (1 s each) have settled, as atan(0.3/9.80665) = 1.7523° of nose-up pitch; a left
turn at 1 m/s and 0.3 rad/s (centripetal 0.3 m/s²) as the same roll, left side up. The
coordination tilt never moves faster than 2°/s, the whole target never faster than 2.5°/s
nor accelerating faster than 10°/s².
"""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.params import ParamError
from engine.platform.cueing import CueingParams, MotionCueing, SmoothLimiter, describe_cueing

D = math.radians
DT = 0.001
G = 9.80665


def run(
    cue: MotionCueing, seconds: float, pitch: float = 0.0, roll: float = 0.0, **motion: float
) -> list[tuple[float, float, float, float]]:
    """(pitch, roll, pitch rate, roll rate) per tick, with constant inputs."""
    out = []
    for _ in range(round(seconds / DT)):
        cue.update(
            pitch,
            roll,
            motion.get("accel", 0.0),
            motion.get("speed", 0.0),
            motion.get("yaw_rate", 0.0),
        )
        out.append((cue.pitch_rad, cue.roll_rad, cue.pitch_rate_radps, cue.roll_rate_radps))
    return out


def max_step(series: list[float]) -> float:
    return max(abs(b - a) for a, b in itertools.pairwise(series)) / DT


def test_sustained_acceleration_gives_atan_a_over_g() -> None:
    cue = MotionCueing(CueingParams(), DT)
    hist = run(cue, 15.0, accel=0.3)
    assert hist[-1][0] == pytest.approx(math.atan(0.3 / G), abs=1e-6)  # 1.7523°
    assert math.degrees(hist[-1][0]) == pytest.approx(1.7523, abs=1e-4)
    assert hist[-1][1] == 0.0
    # Centripetal: v·ω to the left → left side up.
    cue = MotionCueing(CueingParams(), DT)
    hist = run(cue, 15.0, speed=1.0, yaw_rate=0.3)
    assert hist[-1][1] == pytest.approx(math.atan(0.3 / G), abs=1e-6)
    assert hist[-1][0] == 0.0


def test_the_low_pass_takes_a_while_and_the_gain_scales() -> None:
    # Two poles of 1 s: after 1 s a step reaches 1 − 2/e = 26 % (rate limit not binding).
    cue = MotionCueing(CueingParams(), DT)
    run(cue, 1.0, accel=0.3)
    assert cue.tc_pitch_rad / math.atan(0.3 / G) == pytest.approx(1.0 - 2.0 / math.e, abs=0.005)
    half = MotionCueing(CueingParams(tc_gain=0.5), DT)
    assert run(half, 15.0, accel=0.3)[-1][0] == pytest.approx(0.5 * math.atan(0.3 / G), abs=1e-6)
    # Capped at tc_max (3°): 2 m/s² would be 11.5°.
    capped = run(MotionCueing(CueingParams(), DT), 15.0, accel=2.0)
    assert capped[-1][0] == pytest.approx(D(3.0), abs=1e-12)


def test_coordination_tilt_never_faster_than_its_rate_limit() -> None:
    p = CueingParams()
    cue = MotionCueing(p, DT)
    # A hard 2 m/s² step: the low-pass alone would tilt at up to 4.2°/s.
    tc = []
    for _ in range(6000):
        cue.update(0.0, 0.0, 2.0, 0.0, 0.0)
        tc.append(cue.tc_pitch_rad)
    assert max_step(tc) <= p.tc_rate_limit_radps + 1e-9
    assert max_step(tc) == pytest.approx(p.tc_rate_limit_radps, rel=1e-6)  # it did bind


def test_washout_returns_to_the_terrain_angle() -> None:
    p = CueingParams()
    cue = MotionCueing(p, DT)
    terrain = D(2.0)
    run(cue, 20.0, pitch=terrain, accel=0.4)
    shown = cue.pitch_rad
    assert shown == pytest.approx(terrain + math.atan(0.4 / G), abs=1e-5)
    hist = run(cue, 15.0, pitch=terrain)  # the acceleration ends
    pitches = [h[0] for h in hist]
    assert pitches[-1] == pytest.approx(terrain, abs=1e-6)
    assert max_step(pitches) <= p.tc_rate_limit_radps + 1e-9
    assert min(pitches) >= terrain - 1e-6  # no overshoot below the terrain


def test_terrain_step_is_rate_and_acceleration_limited_without_overshoot() -> None:
    p = CueingParams()
    cue = MotionCueing(p, DT)
    hist = run(cue, 6.0, pitch=D(4.76), roll=D(-1.15))
    pitches = [h[0] for h in hist]
    rates = [h[2] for h in hist]
    assert max_step(pitches) <= p.rate_limit_radps + 1e-9
    assert max(abs(r) for r in rates) <= p.rate_limit_radps + 1e-12
    assert max_step(rates) <= p.accel_limit_radps2 + 1e-6
    assert max(pitches) <= D(4.76) + 1e-12
    assert pitches[-1] == pytest.approx(D(4.76), abs=1e-12)
    # By hand: 4.76° at 2.5°/s with 0.25 s ramps at each end takes 4.76/2.5 + 0.25 = 2.15 s.
    reach = next(k for k, x in enumerate(pitches) if x >= D(4.76) - 1e-9) * DT
    assert reach == pytest.approx(4.76 / 2.5 + 0.25, abs=0.02)


def test_a_scenario_steeper_than_the_platform_is_clipped_and_flagged() -> None:
    p = CueingParams()
    cue = MotionCueing(p, DT)
    run(cue, 2.0, pitch=D(5.0))
    assert not cue.terrain_clipped and cue.clipped_ticks == 0
    hist = run(cue, 10.0, pitch=D(14.0), roll=D(-12.0), accel=1.0)
    assert cue.terrain_clipped and cue.clipped_ticks > 0
    assert max(abs(h[0]) for h in hist) <= p.tilt_limit_rad
    assert max(abs(h[1]) for h in hist) <= p.tilt_limit_rad
    assert hist[-1][0] == pytest.approx(p.tilt_limit_rad, abs=1e-12)
    assert hist[-1][1] == pytest.approx(-p.tilt_limit_rad, abs=1e-12)
    # Coordination tilt near the limit is clipped too, but that is not the scenario's fault.
    near = MotionCueing(p, DT)
    run(near, 15.0, pitch=D(8.0), accel=1.0)
    assert near.pitch_rad == pytest.approx(p.tilt_limit_rad)
    assert near.clipped_ticks > 0 and not near.terrain_clipped


def test_non_finite_inputs_mean_level_and_still() -> None:
    cue = MotionCueing(CueingParams(), DT)
    run(cue, 5.0, pitch=math.nan, roll=math.inf, accel=math.nan, speed=math.inf, yaw_rate=1.0)
    assert (cue.pitch_rad, cue.roll_rad) == (0.0, 0.0)


def test_vibration_is_off_by_default_and_bounded_when_on() -> None:
    assert CueingParams().vibration_rate_radps == 0.0
    p = CueingParams(vibration_rad_per_mps=D(0.02), vibration_max_rad=D(0.015), vibration_hz=6.0)
    cue = MotionCueing(p, DT)
    hist = run(cue, 3.0, speed=2.0)
    pitches = [h[0] for h in hist]
    assert max(abs(x) for x in pitches) == pytest.approx(D(0.015), rel=1e-3)  # capped
    # Its rate adds 2π·6·0.015° = 0.57°/s to the smooth part's 2.5°/s.
    assert p.max_target_rate_radps == pytest.approx(D(2.5) + 2 * math.pi * 6 * D(0.015))
    assert max_step(pitches) <= p.max_target_rate_radps + 1e-9


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-0.4, 0.4), min_size=1, max_size=8), st.floats(0.05, 2.0))
def test_the_limiter_keeps_its_bounds_for_any_input_sequence(
    targets: list[float], hold_s: float
) -> None:
    lim = SmoothLimiter(D(2.5), D(10.0), DT)
    values = [0.0]
    rates = [0.0]
    for target in targets:
        for _ in range(round(hold_s / DT)):
            lim.update(target)
            values.append(lim.value)
            rates.append(lim.rate)
    assert max_step(values) <= D(2.5) + 1e-12
    assert max_step(rates) <= D(10.0) + 1e-9
    lo, hi = min(0.0, *targets), max(0.0, *targets)
    assert lo - 1e-12 <= min(values) and max(values) <= hi + 1e-12  # never beyond its inputs


def test_parameters_are_documented_and_validated() -> None:
    rows = describe_cueing()
    assert {r["name"] for r in rows} >= {"cueing.tilt_limit_rad", "cueing.tc_lowpass_s"}
    assert all(r["unit"] and r["doc"] for r in rows)
    assert CueingParams().tilt_limit_rad == pytest.approx(D(9.5))
    with pytest.raises(ParamError, match="out of range"):
        CueingParams(rate_limit_radps=1.0)
    with pytest.raises(ParamError, match="tc_max_rad"):
        CueingParams(tc_max_rad=D(9.6))
