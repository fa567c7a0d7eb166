"""The virtual wheelchair: rigid-body dynamics of chair + user on terrain (DESIGN §3).

State is the pose (x, y, ψ) of the rear-axle midpoint and its forward speed v and yaw
rate ω. Inputs are the two ground forces F_L, F_R [N] (hand-rim torque over wheel radius,
braking included) and the terrain under the chair: its height gradient, rolling resistance
and turn factor. The equations are DESIGN §3 (the paper's eq. 4–5 with its eq. 2 typo
corrected, plus COM offset, rolling and turning resistance):

    m v̇ − m d ω²           = F_L + F_R − m g sin θ − F_rr
    (J + m d²) ω̇ + m d v ω = (b/2)(F_R − F_L) − M_turn − m g d sin φ

The fixed-step integrator splits each step into (1) the driving forces (hands, gravity),
(2) rolling and turning resistance as a decay of |v| and |ω| that can never reverse the
motion, and (3) the gyroscopic coupling m d ω², −m d v ω as an exact rotation of
(√m·v, √I·ω). Step (3) conserves kinetic energy exactly, so on flat ground with no push
the kinetic energy never grows, whatever the step size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from engine.params import G_MPS2, ChairParams

# Width of the tanh that smooths sgn(v) in the rolling resistance, and sgn(ω) in the
# turning resistance: below these a chair on a gentle slope creeps instead of chattering.
ROLL_SMOOTHING_MPS = 0.01
TURN_SMOOTHING_RADPS = 0.02


class TerrainSampler(Protocol):
    """What the chair needs from the terrain at a point (see engine.terrain.Terrain)."""

    def sample(self, x_m: float, y_m: float) -> tuple[float, float, float, float]:
        """(dz/dx, dz/dy, rolling resistance, turn factor) at (x, y)."""
        ...


class Attitude(NamedTuple):
    """Chair attitude on a plane with gradient (gx, gy): pitch θ along the heading, roll φ."""

    sin_pitch: float
    cos_pitch: float
    sin_roll: float


def attitude(gx: float, gy: float, cos_psi: float, sin_psi: float) -> Attitude:
    """Exact pitch and roll of a chair lying in the plane z = gx·x + gy·y.

    Forward slope s = ∇z·(cos ψ, sin ψ); sin θ = s/√(1+s²). The chair's lateral axis is
    n × f (plane normal × forward), whose vertical component is sin φ =
    (∇z·left)/(√(1+|∇z|²)·√(1+s²)), positive when the left side is higher.
    """
    s = gx * cos_psi + gy * sin_psi
    lateral = gy * cos_psi - gx * sin_psi
    f = math.sqrt(1.0 + s * s)
    n = math.sqrt(1.0 + gx * gx + gy * gy)
    return Attitude(s / f, 1.0 / f, lateral / (n * f))


@dataclass(frozen=True)
class ChairState:
    """Pose and velocity of the virtual chair (axle midpoint)."""

    x_m: float = 0.0
    y_m: float = 0.0
    heading_rad: float = 0.0
    speed_mps: float = 0.0
    yaw_rate_radps: float = 0.0


def wheel_speeds(speed_mps: float, yaw_rate_radps: float, track_m: float) -> tuple[float, float]:
    """Rim speeds (left, right) of a chair moving at v, ω: v ∓ ω b/2 (DESIGN §3)."""
    half = 0.5 * track_m * yaw_rate_radps
    return speed_mps - half, speed_mps + half


def body_rates(left_mps: float, right_mps: float, track_m: float) -> tuple[float, float]:
    """(v, ω) from rim speeds: v = (v_L + v_R)/2, ω = (v_R − v_L)/b (eq. 1–2 corrected)."""
    return 0.5 * (left_mps + right_mps), (right_mps - left_mps) / track_m


def inverse_forces(
    chair: ChairParams, accel_mps2: float, yaw_accel_radps2: float, sin_pitch: float
) -> tuple[float, float]:
    """Paper eq. 6 in this sign convention (d = 0, no resistance): forces for a motion.

    F_L = ½ m (a + g sin θ) − (J/b) α,  F_R = ½ m (a + g sin θ) + (J/b) α.
    """
    common = 0.5 * chair.mass_kg * (accel_mps2 + G_MPS2 * sin_pitch)
    turn = chair.yaw_inertia_kgm2 / chair.track_width_m * yaw_accel_radps2
    return common - turn, common + turn


class VirtualChair:
    """Fixed-step integrator of the virtual chair; one call to :meth:`step` per tick.

    Real-time safe: ``step`` allocates nothing but floats. Attributes are public for the
    loop's telemetry; change them only through :meth:`reset`.
    """

    def __init__(self, chair: ChairParams, terrain: TerrainSampler) -> None:
        self.params = chair
        self.terrain = terrain
        self._m = chair.mass_kg
        self._inertia = chair.turning_inertia_kgm2
        self._d = chair.com_offset_m
        self._half_b = 0.5 * chair.track_width_m
        self._m_turn = chair.turn_resistance_nm
        # Rotation rate of (√m v, √I ω) per unit ω: the gyroscopic coupling is energy-neutral.
        self._gyro = math.sqrt(self._m) * self._d / math.sqrt(self._inertia)
        self._sqrt_ratio = math.sqrt(self._inertia / self._m)
        self.x_m = 0.0
        self.y_m = 0.0
        self.heading_rad = 0.0
        self.speed_mps = 0.0
        self.yaw_rate_radps = 0.0
        self.accel_mps2 = 0.0
        self.yaw_accel_radps2 = 0.0
        self.sin_pitch = 0.0
        self.sin_roll = 0.0
        self.rolling_resistance = 0.0

    def reset(self, state: ChairState) -> None:
        self.x_m = state.x_m
        self.y_m = state.y_m
        self.heading_rad = state.heading_rad
        self.speed_mps = state.speed_mps
        self.yaw_rate_radps = state.yaw_rate_radps
        self.accel_mps2 = 0.0
        self.yaw_accel_radps2 = 0.0

    def state(self) -> ChairState:
        return ChairState(self.x_m, self.y_m, self.heading_rad, self.speed_mps, self.yaw_rate_radps)

    def kinetic_energy_j(self) -> float:
        """½ m v² + ½ (J + m d²) ω² (the COM moves at (v, dω) in the chair frame)."""
        return 0.5 * self._m * self.speed_mps**2 + 0.5 * self._inertia * self.yaw_rate_radps**2

    def step(self, dt_s: float, force_left_n: float, force_right_n: float) -> None:
        """Advance by ``dt_s`` with the two ground forces held constant over the step.

        Hot path (once per tick live, ten times per tick in the reference): locals only.
        """
        m = self._m
        inertia = self._inertia
        v = self.speed_mps
        w = self.yaw_rate_radps
        psi = self.heading_rad
        x = self.x_m
        y = self.y_m
        cos_psi = math.cos(psi)
        sin_psi = math.sin(psi)
        gx, gy, crr, turn_factor = self.terrain.sample(x, y)
        s = gx * cos_psi + gy * sin_psi
        f = math.sqrt(1.0 + s * s)
        sin_pitch = s / f
        sin_roll = (gy * cos_psi - gx * sin_psi) / (math.sqrt(1.0 + gx * gx + gy * gy) * f)

        # (1) driving forces: hands and gravity.
        v1 = v + dt_s * ((force_left_n + force_right_n) / m - G_MPS2 * sin_pitch)
        w1 = (
            w
            + dt_s
            * (self._half_b * (force_right_n - force_left_n) - m * G_MPS2 * self._d * sin_roll)
            / inertia
        )

        # (2) resistance as F(v) = k(v)·v with k ≥ 0: an explicit step while dt·k/m ≤ 1
        # (exact steady states), implicit beyond (a stiff scrub moment): |v| only shrinks.
        roll_n = crr * m * G_MPS2 / f  # c_rr m g cos θ
        if v1 == 0.0:
            r_v = dt_s / m * roll_n / ROLL_SMOOTHING_MPS
        else:
            r_v = dt_s / m * roll_n * math.tanh(v1 / ROLL_SMOOTHING_MPS) / v1
        v2 = v1 * (1.0 - r_v) if r_v <= 1.0 else v1 / (1.0 + r_v)
        turn_nm = self._m_turn * turn_factor
        if w1 == 0.0:
            r_w = dt_s / inertia * turn_nm / TURN_SMOOTHING_RADPS
        else:
            r_w = dt_s / inertia * turn_nm * math.tanh(w1 / TURN_SMOOTHING_RADPS) / w1
        w2 = w1 * (1.0 - r_w) if r_w <= 1.0 else w1 / (1.0 + r_w)

        # (3) gyroscopic coupling, exact rotation of (√m v, √I ω) by angle g·ω·dt.
        gyro = self._gyro
        if gyro != 0.0 and w2 != 0.0:
            angle = gyro * w2 * dt_s
            c = math.cos(angle)
            sn = math.sin(angle)
            ratio = self._sqrt_ratio  # √(I/m)
            v3 = c * v2 + sn * ratio * w2
            w3 = c * w2 - sn * v2 / ratio
        else:
            v3 = v2
            w3 = w2

        # Pose with the mid-step velocity and heading (second order in the kinematics);
        # cos/sin of the mid heading to first order in its small increment δ.
        d_psi = dt_s * 0.5 * (w + w3)
        half = 0.5 * d_psi
        step_m = dt_s * 0.5 * (v + v3)
        self.x_m = x + step_m * (cos_psi - half * sin_psi)
        self.y_m = y + step_m * (sin_psi + half * cos_psi)
        self.heading_rad = psi + d_psi
        self.accel_mps2 = (v3 - v) / dt_s
        self.yaw_accel_radps2 = (w3 - w) / dt_s
        self.speed_mps = v3
        self.yaw_rate_radps = w3
        self.sin_pitch = sin_pitch
        self.sin_roll = sin_roll
        self.rolling_resistance = crr

    def wheel_speeds_mps(self) -> tuple[float, float]:
        half = self._half_b * self.yaw_rate_radps
        return self.speed_mps - half, self.speed_mps + half

    def wheel_accels_mps2(self) -> tuple[float, float]:
        half = self._half_b * self.yaw_accel_radps2
        return self.accel_mps2 - half, self.accel_mps2 + half


def continuous_derivatives(
    chair: ChairParams,
    speed_mps: float,
    yaw_rate_radps: float,
    force_left_n: float,
    force_right_n: float,
    att: Attitude,
    rolling_resistance: float,
    turn_factor: float = 1.0,
) -> tuple[float, float]:
    """(v̇, ω̇) of DESIGN §3 exactly as printed, for analytic tests of the integrator."""
    m = chair.mass_kg
    d = chair.com_offset_m
    inertia = chair.turning_inertia_kgm2
    f_rr = (
        rolling_resistance * m * G_MPS2 * att.cos_pitch * math.tanh(speed_mps / ROLL_SMOOTHING_MPS)
    )
    m_turn = (
        chair.turn_resistance_nm * turn_factor * math.tanh(yaw_rate_radps / TURN_SMOOTHING_RADPS)
    )
    v_dot = (
        force_left_n + force_right_n - m * G_MPS2 * att.sin_pitch - f_rr
    ) / m + d * yaw_rate_radps**2
    w_dot = (
        0.5 * chair.track_width_m * (force_right_n - force_left_n)
        - m_turn
        - m * G_MPS2 * d * att.sin_roll
        - m * d * speed_mps * yaw_rate_radps
    ) / inertia
    return v_dot, w_dot
