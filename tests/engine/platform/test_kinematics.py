"""Platform kinematics against hand-derived cases, and the IK/FK round trip everywhere.

Hand cases use a single actuator a distance d from the pivot, standing vertical with a
pin-to-pin length L at level: its deck point is (d, 0, 0), its base point (d, 0, −L).
Pitching by θ moves the deck point to (d cos θ, 0, d sin θ), so its length is

    ℓ(θ)² = (d cos θ − d)² + (L + d sin θ)² = 2d²(1 − cos θ) + 2Ld sin θ + L²

(Δℓ ≈ d sin θ for small θ). With d = 0.2 m, L = 0.4 m, θ = 5°: ℓ² = 0.000304 + 0.013945 +
0.16 = 0.174249 m², ℓ = 0.417432 m, Δℓ = 17.4318 mm (d sin θ = 17.4311 mm: the actuator's
own lean adds 0.7 µm).
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.platform.forward_solver import ForwardSolver
from engine.platform.kinematics import (
    KinematicsError,
    PlatformGeometry,
    PlatformKinematics,
)

D = math.radians
PAIR = PlatformKinematics(PlatformGeometry.rear_pair())
TRIPLE = PlatformKinematics(PlatformGeometry.front_and_rear_pair())
STROKE_M = 0.152


def hand_length(d: float, length: float, angle: float) -> float:
    return math.sqrt(
        2 * d * d * (1 - math.cos(angle)) + 2 * length * d * math.sin(angle) + length**2
    )


def test_single_actuator_ahead_of_the_pivot_by_hand() -> None:
    # Two actuators: one ahead of the pivot on the x axis, one beside it on the y axis.
    geo = PlatformGeometry.vertical(((0.2, 0.0, 0.0), (0.0, 0.2, 0.0)), 0.4, 0.076)
    kin = PlatformKinematics(geo)
    ell = kin.lengths_m(D(5.0), 0.0)
    assert ell[0] == pytest.approx(0.417432, abs=1e-6)
    assert ell[0] == pytest.approx(hand_length(0.2, 0.4, D(5.0)), abs=1e-12)
    assert kin.inverse(D(5.0), 0.0)[0] - 0.076 == pytest.approx(0.0174318, abs=1e-7)
    assert 0.2 * math.sin(D(5.0)) == pytest.approx(0.0174311, abs=1e-7)
    # Pitch moves the deck point on the y axis sideways only: its length barely changes.
    assert ell[1] == pytest.approx(0.4, abs=1e-12)
    # Rolling by φ (no pitch) lifts the one on the y axis as the first was lifted by pitch.
    ell_r = kin.lengths_m(0.0, D(5.0))
    assert ell_r[1] == pytest.approx(hand_length(0.2, 0.4, D(5.0)), abs=1e-12)
    assert ell_r[0] == pytest.approx(0.4, abs=1e-12)


def test_rear_pair_signs_follow_the_conventions() -> None:
    level = PAIR.level_extensions_m()
    assert level == pytest.approx((0.076, 0.076), abs=1e-15)
    up = PAIR.inverse(D(5.0), 0.0)  # nose up: the rear actuators (behind the pivot) retract
    assert up[0] == pytest.approx(up[1]) and up[0] < 0.076
    assert 0.076 - up[0] == pytest.approx(
        0.076 - (hand_length(0.2, 0.4, D(-5.0)) - 0.324), abs=1e-9
    )
    left_up = PAIR.inverse(0.0, D(5.0))  # left side up: the left actuator (index 0) extends
    assert left_up[0] > 0.076 > left_up[1]
    assert left_up[0] - 0.076 == pytest.approx(hand_length(0.2, 0.4, D(5.0)) - 0.4, abs=1e-12)


def test_roll_is_the_attitude_roll_not_the_joint_angle() -> None:
    # sin φ = cos θ sin φ_c: the deck's lateral axis rises by exactly sin φ per metre.
    pitch, roll = D(8.0), D(6.0)
    jroll = PlatformKinematics.joint_roll(pitch, roll)
    rot = PlatformKinematics.rotation(pitch, jroll)
    lateral_z = rot[2][1]  # z component of the deck's y axis
    forward_z = rot[2][0]
    assert lateral_z == pytest.approx(math.sin(roll), abs=1e-15)
    assert forward_z == pytest.approx(math.sin(pitch), abs=1e-15)
    assert rot[1][0] == 0.0  # the forward axis never leans sideways (pitch axis on the base)


def test_jacobian_matches_finite_differences() -> None:
    for kin in (PAIR, TRIPLE):
        p, r, h = D(4.0), D(-3.0), 1e-6
        jac = kin.jacobian(p, r)
        plus_p, minus_p = kin.inverse(p + h, r), kin.inverse(p - h, r)
        plus_r, minus_r = kin.inverse(p, r + h), kin.inverse(p, r - h)
        for i, (jp, jr) in enumerate(jac):
            assert jp == pytest.approx((plus_p[i] - minus_p[i]) / (2 * h), abs=1e-8)
            assert jr == pytest.approx((plus_r[i] - minus_r[i]) / (2 * h), abs=1e-8)


def test_lever_of_the_rear_pair_by_hand() -> None:
    # At level J = [[−0.2, 0.2], [−0.2, −0.2]] m/rad: J⁻¹ = [[−2.5, −2.5], [2.5, −2.5]],
    # rows sum to 5 rad/m, so no actuator pair at v m/s tilts faster than 5 v rad/s.
    assert PAIR.max_tilt_rate_per_speed() == pytest.approx(5.0, rel=1e-9)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-D(15.0), D(15.0)),
    st.floats(-D(15.0), D(15.0)),
    st.sampled_from(("pair", "triple")),
)
def test_inverse_then_forward_round_trip(pitch: float, roll: float, which: str) -> None:
    kin = PAIR if which == "pair" else TRIPLE
    ext = kin.inverse(pitch, roll)
    p, r, _ = kin.forward(ext)
    assert abs(p - pitch) < 1e-9 and abs(r - roll) < 1e-9
    assert max(abs(a - b) for a, b in zip(kin.inverse(p, r), ext, strict=True)) < 1e-9


@settings(max_examples=300, deadline=None)
@given(st.floats(0.0, STROKE_M), st.floats(0.0, STROKE_M))
def test_forward_then_inverse_round_trip_over_the_whole_stroke(e0: float, e1: float) -> None:
    # Every pair of extensions the two actuators can reach is an attitude (even the
    # extremes, ±22° beyond the tilt limit): FK finds it and IK gives the extensions back.
    p, r, _ = PAIR.forward((e0, e1))
    back = PAIR.inverse(p, r)
    assert abs(back[0] - e0) < 1e-9 and abs(back[1] - e1) < 1e-9


@settings(max_examples=200, deadline=None)
@given(st.floats(-D(10.0), D(10.0)), st.floats(-D(10.0), D(10.0)))
def test_the_ticks_solver_agrees_with_forward(pitch: float, roll: float) -> None:
    solver = ForwardSolver(PAIR)
    assert solver.solve(PAIR.inverse(0.0, 0.0)) == pytest.approx((0.0, 0.0), abs=1e-13)
    # A whole path from level to the attitude, 5e-5 rad per tick (3°/s at 1 kHz): each
    # single step leaves M·Δ² ≈ 0.25 × (7e-5)² ≈ 1.2e-9 rad at most (the docstring's bound).
    n = max(1, int(max(abs(pitch), abs(roll)) / 5e-5))
    worst = 0.0
    for k in range(1, n + 1):
        p, r = pitch * k / n, roll * k / n
        got = solver.solve(PAIR.inverse(p, r))
        assert got is not None
        worst = max(worst, abs(got[0] - p), abs(got[1] - r))
    assert worst < 2e-9
    assert solver.iterations == 1  # the warm single step was taken


def test_forward_refuses_what_no_attitude_gives() -> None:
    with pytest.raises(KinematicsError):
        PAIR.forward((0.076, math.nan))
    with pytest.raises(KinematicsError):
        PAIR.forward((0.076,))
    assert ForwardSolver(PAIR).solve((0.076, math.inf)) is None
    # Three actuators that disagree: Gauss-Newton still finds the least-squares attitude,
    # so inconsistent readings are caught by the supervisor's travel and tilt checks.
    p, r, _ = TRIPLE.forward(TRIPLE.inverse(D(3.0), D(2.0)))
    assert (p, r) == pytest.approx((D(3.0), D(2.0)), abs=1e-12)


def test_geometry_is_validated() -> None:
    with pytest.raises(KinematicsError, match="2 or 3"):
        PlatformGeometry.vertical(((0.2, 0.0, 0.0),), 0.4, 0.076)
    with pytest.raises(KinematicsError, match="pitch and roll"):
        # Both on the x axis, on a line through the pivot: roll is not controllable.
        PlatformGeometry.vertical(((0.2, 0.0, 0.0), (-0.2, 0.0, 0.0)), 0.4, 0.076)
    with pytest.raises(KinematicsError, match="shorter"):
        PlatformGeometry.rear_pair(length_at_level_m=0.05)
    with pytest.raises(KinematicsError, match="finite"):
        PlatformGeometry.vertical(((0.2, math.nan, 0.0), (0.0, 0.2, 0.0)), 0.4, 0.076)
    with pytest.raises(KinematicsError, match="not reachable"):
        PAIR.inverse(D(80.0), D(30.0))
