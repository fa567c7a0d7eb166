"""Analytic cases of the virtual chair (DESIGN §3), each checkable by hand."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.chair import (
    ChairState,
    VirtualChair,
    attitude,
    body_rates,
    continuous_derivatives,
    inverse_forces,
    tanh_decay,
    wheel_speeds,
)
from engine.params import G_MPS2, ChairParams
from tests.engine.plane import Plane

DT = 1e-3
CHAIR = ChairParams()


def run(chair: VirtualChair, seconds: float, f_l: float = 0.0, f_r: float = 0.0) -> None:
    for _ in range(round(seconds / DT)):
        chair.step(DT, f_l, f_r)


def test_kinematics_sign_conventions() -> None:
    # Right wheel faster → ω > 0, a left turn (DESIGN §2); eq. 2 is a difference.
    v, w = body_rates(1.0, 1.2, 0.5)
    assert v == pytest.approx(1.1)
    assert w == pytest.approx(0.4)
    assert wheel_speeds(v, w, 0.5) == pytest.approx((1.0, 1.2))


def test_attitude_pitch_and_roll_signs() -> None:
    # Facing east up a 1:12 ramp rising to the east: nose up, sin θ = s/√(1+s²).
    att = attitude(1 / 12, 0.0, 1.0, 0.0)
    assert att.sin_pitch == pytest.approx((1 / 12) / math.sqrt(1 + 1 / 144))
    assert att.sin_roll == pytest.approx(0.0)
    # Facing east with the ground rising to the north (the chair's left): left side up.
    att = attitude(0.0, 0.02, 1.0, 0.0)
    assert att.sin_roll == pytest.approx(0.02 / math.sqrt(1.0004))
    assert att.sin_pitch == pytest.approx(0.0)
    # Facing north on the same ground: now it is an uphill.
    att = attitude(0.0, 0.02, 0.0, 1.0)
    assert att.sin_pitch > 0.0 and abs(att.sin_roll) < 1e-12


def test_coast_down_on_flat_decelerates_at_crr_g() -> None:
    crr = 0.012
    chair = VirtualChair(ChairParams(com_offset_m=0.0), Plane(rolling_resistance=crr))
    chair.reset(ChairState(speed_mps=1.5))
    run(chair, 2.0)
    # v(t) = v0 − c_rr g t while v ≫ the tanh smoothing width.
    assert chair.speed_mps == pytest.approx(1.5 - crr * G_MPS2 * 2.0, abs=2e-4)
    assert chair.x_m == pytest.approx(1.5 * 2.0 - 0.5 * crr * G_MPS2 * 4.0, abs=1e-3)


def test_coast_down_a_ramp_accelerates_at_g_sin_minus_rr() -> None:
    grade = 1 / 12
    crr = 0.01
    chair = VirtualChair(ChairParams(com_offset_m=0.0), Plane.grade(grade, crr=crr))
    # Facing west, i.e. downhill, rolling at 0.5 m/s.
    chair.reset(ChairState(heading_rad=math.pi, speed_mps=0.5))
    run(chair, 1.0)
    theta = math.atan(grade)
    expected_accel = G_MPS2 * (math.sin(theta) - crr * math.cos(theta))
    assert chair.speed_mps == pytest.approx(0.5 + expected_accel * 1.0, abs=1e-3)


def test_steady_force_holds_speed_up_a_ramp() -> None:
    grade = 1 / 12
    crr = 0.01
    chair_p = ChairParams(com_offset_m=0.0)
    chair = VirtualChair(chair_p, Plane.grade(grade, crr=crr))
    chair.reset(ChairState(speed_mps=1.0))
    theta = math.atan(grade)
    total = chair_p.mass_kg * G_MPS2 * (math.sin(theta) + crr * math.cos(theta))
    # 90 kg: 73.2 N of gravity + 8.8 N of rolling resistance, split over two wheels.
    assert total == pytest.approx(82.0, abs=0.5)
    run(chair, 5.0, total / 2, total / 2)
    assert chair.speed_mps == pytest.approx(1.0, abs=1e-6)
    assert chair.x_m == pytest.approx(5.0 * math.cos(0.0), abs=1e-3)


def test_spin_on_the_spot_with_centred_com() -> None:
    chair_p = ChairParams(com_offset_m=0.0, turn_resistance_nm=0.0)
    chair = VirtualChair(chair_p, Plane())
    f = 20.0
    run(chair, 0.5, -f, f)
    # ω̇ = (b/2)(F_R − F_L)/J = 0.28·40/7.5
    alpha = 0.5 * chair_p.track_width_m * 2 * f / chair_p.yaw_inertia_kgm2
    assert chair.yaw_rate_radps == pytest.approx(alpha * 0.5, rel=1e-6)
    assert chair.speed_mps == pytest.approx(0.0, abs=1e-12)
    assert math.hypot(chair.x_m, chair.y_m) < 1e-9
    assert chair.heading_rad == pytest.approx(0.5 * alpha * 0.25, rel=1e-3)


def test_spin_with_com_offset_moves_the_axle_forward() -> None:
    # With d > 0 and no net forward force, the COM cannot accelerate: v̇ = d ω² > 0.
    chair_p = ChairParams(com_offset_m=0.15, turn_resistance_nm=0.0)
    chair = VirtualChair(chair_p, Plane())
    chair.reset(ChairState(yaw_rate_radps=2.0))
    chair.step(DT, 0.0, 0.0)
    assert chair.accel_mps2 == pytest.approx(0.15 * 4.0, rel=2e-3)


def test_cross_slope_turns_the_front_downhill() -> None:
    # Facing east, ground rising to the north: left side up (φ > 0) → turns right (ω̇ < 0).
    grade = 0.02
    chair_p = ChairParams(turn_resistance_nm=0.0)
    chair = VirtualChair(chair_p, Plane(0.0, grade))
    chair.step(DT, 0.0, 0.0)
    sin_phi = grade / math.sqrt(1 + grade**2)
    expected = (
        -chair_p.mass_kg * G_MPS2 * chair_p.com_offset_m * sin_phi / (chair_p.turning_inertia_kgm2)
    )
    assert chair.yaw_accel_radps2 == pytest.approx(expected, rel=1e-3)
    assert expected < 0.0
    # Left alone it keeps turning right, towards the downhill side (south).
    run(chair, 3.0)
    assert chair.heading_rad < -0.05
    assert chair.y_m < 0.0


def test_integrator_matches_continuous_equations() -> None:
    chair_p = ChairParams()
    terrain = Plane(0.03, -0.02, 0.015)
    chair = VirtualChair(chair_p, terrain)
    chair.reset(ChairState(heading_rad=0.3, speed_mps=1.2, yaw_rate_radps=0.4))
    chair.step(1e-5, 30.0, 10.0)
    att = attitude(0.03, -0.02, math.cos(0.3), math.sin(0.3))
    v_dot, w_dot = continuous_derivatives(chair_p, 1.2, 0.4, 30.0, 10.0, att, 0.015)
    assert chair.accel_mps2 == pytest.approx(v_dot, rel=1e-3)
    assert chair.yaw_accel_radps2 == pytest.approx(w_dot, rel=1e-3)


def test_paper_eq6_inverse_round_trip() -> None:
    # d = 0 and no resistance: forces from eq. 6 reproduce the requested a and α.
    chair_p = ChairParams(com_offset_m=0.0, turn_resistance_nm=0.0)
    grade = 0.05
    chair = VirtualChair(chair_p, Plane.grade(grade))
    chair.reset(ChairState(speed_mps=0.8, yaw_rate_radps=0.1))
    sin_t = grade / math.sqrt(1 + grade**2)
    f_l, f_r = inverse_forces(chair_p, 0.6, -0.4, sin_t)
    chair.step(1e-6, f_l, f_r)
    assert chair.accel_mps2 == pytest.approx(0.6, rel=1e-4)
    assert chair.yaw_accel_radps2 == pytest.approx(-0.4, rel=1e-4)


@settings(max_examples=150, deadline=None)
@given(
    v0=st.floats(-3.0, 3.0),
    w0=st.floats(-3.0, 3.0),
    d=st.floats(0.0, 0.5),
    crr=st.floats(0.0, 0.2),
    m_turn=st.floats(0.0, 50.0),
    dt=st.sampled_from([1e-4, 5e-4, 1e-3, 2e-3]),
)
def test_flat_coasting_never_gains_energy(
    v0: float, w0: float, d: float, crr: float, m_turn: float, dt: float
) -> None:
    chair = VirtualChair(
        ChairParams(com_offset_m=d, turn_resistance_nm=m_turn), Plane(rolling_resistance=crr)
    )
    chair.reset(ChairState(speed_mps=v0, yaw_rate_radps=w0))
    energy = chair.kinetic_energy_j()
    for _ in range(200):
        chair.step(dt, 0.0, 0.0)
        new = chair.kinetic_energy_j()
        assert math.isfinite(new)
        assert new <= energy * (1 + 1e-12) + 1e-15
        energy = new


@settings(max_examples=100, deadline=None)
@given(
    f_l=st.floats(-400, 400),
    f_r=st.floats(-400, 400),
    gx=st.floats(-0.25, 0.25),
    gy=st.floats(-0.25, 0.25),
)
def test_integrator_stays_finite(f_l: float, f_r: float, gx: float, gy: float) -> None:
    chair = VirtualChair(ChairParams(), Plane(gx, gy, 0.02))
    for _ in range(500):
        chair.step(DT, f_l, f_r)
    for value in (chair.x_m, chair.y_m, chair.heading_rad, chair.speed_mps, chair.yaw_rate_radps):
        assert math.isfinite(value)


def test_tanh_decay_is_the_exact_solution() -> None:
    # ẋ = −c tanh(x/ε) integrated finely by RK4 against the closed form.
    c, eps = 0.3, 0.01
    for x0 in (0.5, 0.02, -0.005, 3.0):
        x = x0
        h = 1e-5
        for _ in range(20_000):  # 0.2 s
            k1 = -c * math.tanh(x / eps)
            k2 = -c * math.tanh((x + 0.5 * h * k1) / eps)
            k3 = -c * math.tanh((x + 0.5 * h * k2) / eps)
            k4 = -c * math.tanh((x + h * k3) / eps)
            x += h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
        assert tanh_decay(x0, c * 0.2, eps) == pytest.approx(x, abs=1e-9)
    # Never changes sign, whatever the decrement.
    assert 0.0 <= tanh_decay(0.01, 100.0, 0.01) < 1e-12


def test_step_is_the_documented_splitting() -> None:
    # K/2 G/2 D/2 R D/2 G/2 K/2 composed from the sub-step methods equals step().
    chair_p = ChairParams()
    terrain = Plane(0.02, -0.03, 0.02)
    a = VirtualChair(chair_p, terrain)
    b = VirtualChair(chair_p, terrain)
    start = ChairState(1.0, 2.0, 0.4, 0.9, 0.25)
    a.reset(start)
    b.reset(start)
    dt, f_l, f_r = 1e-3, 30.0, 45.0
    a.step(dt, f_l, f_r)
    b._sample()
    m, inertia = chair_p.mass_kg, chair_p.turning_inertia_kgm2
    drive_v = (f_l + f_r) / m
    drive_w = 0.5 * chair_p.track_width_m * (f_r - f_l) / inertia
    g_w = m * G_MPS2 * chair_p.com_offset_m / inertia
    v = 0.9 + dt / 2 * (drive_v - G_MPS2 * b.sin_pitch)
    w = 0.25 + dt / 2 * (drive_w - g_w * b.sin_roll)
    v, w = b._gyro_rotate(dt / 2, v, w)
    x = 1.0 + dt / 2 * v * math.cos(0.4 + dt / 4 * w)
    y = 2.0 + dt / 2 * v * math.sin(0.4 + dt / 4 * w)
    psi = 0.4 + dt / 2 * w
    v, w = b._resist(dt, v, w)
    x += dt / 2 * v * math.cos(psi + dt / 4 * w)
    y += dt / 2 * v * math.sin(psi + dt / 4 * w)
    psi += dt / 2 * w
    v, w = b._gyro_rotate(dt / 2, v, w)
    b.x_m, b.y_m, b.heading_rad = x, y, psi
    b._sample()
    v += dt / 2 * (drive_v - G_MPS2 * b.sin_pitch)
    w += dt / 2 * (drive_w - g_w * b.sin_roll)
    assert (a.x_m, a.y_m, a.heading_rad) == pytest.approx((x, y, psi), rel=1e-12)
    assert a.speed_mps == pytest.approx(v, rel=1e-12)
    assert a.yaw_rate_radps == pytest.approx(w, rel=1e-12)


@pytest.mark.parametrize(
    ("slope", "crr"),
    [(0.0, 0.015), (0.08, 0.0)],  # resistance and turning on flat; slopes and cross-slopes
)
def test_integrator_is_second_order(slope: float, crr: float) -> None:
    # Halving the step divides the error by about four (first order would be two).
    # (With both slopes and rolling resistance, c_rr·cos θ is held over a step: a
    # first-order term, but of order 1e-6 m over 4 s.)
    class Bumpy:
        def sample(self, x_m: float, y_m: float) -> tuple[float, float, float, float]:
            return slope * math.sin(0.7 * x_m), slope / 4 * math.cos(0.5 * y_m), crr, 1.0

    def final(dt: float) -> tuple[float, float]:
        chair = VirtualChair(ChairParams(), Bumpy())
        chair.reset(ChairState(speed_mps=1.0, yaw_rate_radps=0.3))
        for _ in range(round(4.0 / dt)):
            chair.step(dt, 20.0, 26.0)
        return chair.x_m, chair.y_m

    fine = final(1e-4)
    e1 = math.dist(final(4e-3), fine)
    e2 = math.dist(final(2e-3), fine)
    assert 3.5 < e1 / e2 < 4.5
