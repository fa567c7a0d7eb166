"""The virtual wheelchair: rigid-body dynamics of chair + user on terrain (DESIGN §3).

State is the pose (x, y, ψ) of the rear-axle midpoint and its forward speed v and yaw
rate ω. Inputs are the two ground forces F_L, F_R [N] (hand-rim torque over wheel radius,
braking included) and the terrain under the chair: its height gradient, rolling resistance
and turn factor. The equations are DESIGN §3 (the paper's eq. 4–5 with its eq. 2 typo
corrected, plus COM offset, rolling and turning resistance):

    m v̇ − m d ω²           = F_L + F_R − m g sin θ − F_rr
    (J + m d²) ω̇ + m d v ω = (b/2)(F_R − F_L) − M_turn − m g d sin φ

The fixed-step integrator is a symmetric (Strang) splitting, second order in the step:
a half kick of the driving forces (hands, gravity and the cross-slope moment, from the
terrain at the current pose), half a step of the gyroscopic coupling m d ω², −m d v ω (an
energy-neutral rotation of (√m·v, √I·ω)), half the drift of the pose, a whole step of
rolling and turning resistance (solved exactly), then the same halves in reverse order, the
last half kick with the terrain at the new pose — kept for the next step's first half kick, so each
step samples the terrain once. Second order matters here: on a slope a chair with its
COM ahead of the axle is unstable in yaw facing uphill (it wants to turn downhill), so
first-order heading errors grow. The resistance steps can only shrink |v| and |ω| and
the rotation conserves kinetic energy, so on flat ground with no push the kinetic energy
never grows.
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


def tanh_decay(value: float, decrement: float, width: float) -> float:
    """Exact solution of ẋ = −c·tanh(x/ε) after a time t, with decrement = c·t, width = ε.

    ε·ln sinh(x/ε) falls linearly at rate c, so x(t) = ε·asinh(sinh(x₀/ε)·e^{−ct/ε});
    far from zero (|x|/ε > 30, where tanh = 1 to 1e-26) it is the plain x₀ − c·t·sgn x₀,
    evaluated without overflow.
    """
    if decrement <= 0.0 or value == 0.0:
        return value
    u = abs(value) / width
    y = u - decrement / width
    if u < 1e-4:
        # sinh and asinh are the identity to u²/6 < 2e-9 here: a chair at rest.
        return value * math.exp(-decrement / width)
    if u < 30.0:
        out = width * math.asinh(math.sinh(u) * math.exp(-decrement / width))
    elif y > 30.0:
        out = width * y
    else:
        out = width * math.asinh(0.5 * math.exp(y))
    return out if value > 0.0 else -out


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
        self._gyro_half = 0.25 * self._gyro  # t = (g·ω·h)/2 with h = dt/2
        self._gravity_w = self._m * G_MPS2 * self._d / self._inertia
        self._coriolis_quarter = 0.25 * self._m * self._d / self._inertia  # ½·(m d/I)·(dt/2)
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
        self._cos_pitch = 1.0
        self._turn_factor = 1.0
        self._sampled = False

    def reset(self, state: ChairState) -> None:
        self.x_m = state.x_m
        self.y_m = state.y_m
        self.heading_rad = state.heading_rad
        self.speed_mps = state.speed_mps
        self.yaw_rate_radps = state.yaw_rate_radps
        self.accel_mps2 = 0.0
        self.yaw_accel_radps2 = 0.0
        self._sampled = False

    def state(self) -> ChairState:
        return ChairState(self.x_m, self.y_m, self.heading_rad, self.speed_mps, self.yaw_rate_radps)

    def kinetic_energy_j(self) -> float:
        """½ m v² + ½ (J + m d²) ω² (the COM moves at (v, dω) in the chair frame)."""
        return 0.5 * self._m * self.speed_mps**2 + 0.5 * self._inertia * self.yaw_rate_radps**2

    def _sample(self) -> None:
        """Terrain and attitude at the current pose, cached for the next half kick."""
        cos_psi = math.cos(self.heading_rad)
        sin_psi = math.sin(self.heading_rad)
        gx, gy, crr, turn_factor = self.terrain.sample(self.x_m, self.y_m)
        s = gx * cos_psi + gy * sin_psi
        f = math.sqrt(1.0 + s * s)
        self.sin_pitch = s / f
        self._cos_pitch = 1.0 / f
        self.sin_roll = (gy * cos_psi - gx * sin_psi) / (math.sqrt(1.0 + gx * gx + gy * gy) * f)
        self.rolling_resistance = crr
        self._turn_factor = turn_factor

    def _resist(self, h_s: float, v: float, w: float) -> tuple[float, float]:
        """Rolling and turning resistance alone over ``h_s``, solved exactly (see
        :func:`tanh_decay`): |v| and |ω| only shrink and never change sign."""
        decel = self.rolling_resistance * G_MPS2 * self._cos_pitch  # c_rr g cos θ
        v = tanh_decay(v, decel * h_s, ROLL_SMOOTHING_MPS)
        w = tanh_decay(
            w, self._m_turn * self._turn_factor / self._inertia * h_s, TURN_SMOOTHING_RADPS
        )
        return v, w

    def _gyro_rotate(self, h_s: float, v: float, w: float) -> tuple[float, float]:
        """The gyroscopic coupling alone over ``h_s``: a rotation of (√m v, √I ω) by the
        angle g·ω·h, with ω at the sub-step's midpoint (the rate itself turns as the
        rotation proceeds, ω̇ = −(m d/I) v ω; taking it at the midpoint keeps the whole
        splitting second order). The Cayley form (c, s) = ((1 − t²), 2t)/(1 + t²), t = angle/2, is
        exactly orthogonal (energy-neutral) and needs no trigonometry; its angle differs
        from g·ω·h by (g·ω·h)³/12, about 1e-13 rad per step here."""
        t = 0.5 * self._gyro * w * (1.0 - 0.5 * self._m * self._d / self._inertia * v * h_s) * h_s
        if t == 0.0:
            return v, w
        k = 1.0 / (1.0 + t * t)
        c = (1.0 - t * t) * k
        sn = 2.0 * t * k
        ratio = self._sqrt_ratio  # √(I/m)
        return c * v + sn * ratio * w, c * w - sn * v / ratio

    def step(self, dt_s: float, force_left_n: float, force_right_n: float) -> None:
        """Advance by ``dt_s`` with the two ground forces held constant over the step.

        Hot path (once per tick live, ten times per tick in the reference): the splitting
        of the module docstring, written out inline — :meth:`_resist` and
        :meth:`_gyro_rotate` are the same sub-steps as functions, and the tests check that
        this method agrees with them.
        """
        if not self._sampled:
            self._sample()
            self._sampled = True
        m = self._m
        inertia = self._inertia
        half = 0.5 * dt_s
        v0 = self.speed_mps
        w0 = self.yaw_rate_radps
        drive_v = (force_left_n + force_right_n) / m
        drive_w = self._half_b * (force_right_n - force_left_n) / inertia
        gravity_w = self._gravity_w
        # K/2: first half kick with the terrain at the current pose.
        v = v0 + half * (drive_v - G_MPS2 * self.sin_pitch)
        w = w0 + half * (drive_w - gravity_w * self.sin_roll)
        # G/2: gyroscopic coupling (Cayley rotation of (√m v, √I ω)), its rate taken at the
        # sub-step's midpoint (ω̇ = −(m d/I) v ω) to keep second order.
        ratio = self._sqrt_ratio
        t = self._gyro_half * w * (1.0 - self._coriolis_quarter * v * dt_s) * dt_s
        if t != 0.0:
            k = 1.0 / (1.0 + t * t)
            c = (1.0 - t * t) * k
            sn = 2.0 * t * k
            v, w = c * v + sn * ratio * w, c * w - sn * v / ratio
        # D/2: drift of the pose along an arc at (v, ω).
        quarter = 0.5 * half
        psi = self.heading_rad
        arc = half * v
        x = self.x_m + arc * math.cos(psi + quarter * w)
        y = self.y_m + arc * math.sin(psi + quarter * w)
        psi += half * w
        # R: rolling and turning resistance over the whole step, exactly (fast path far
        # from zero, where tanh = 1 to 1e-26).
        dec_v = self.rolling_resistance * G_MPS2 * self._cos_pitch * dt_s
        dec_w = self._m_turn * self._turn_factor / inertia * dt_s
        eps_v = ROLL_SMOOTHING_MPS
        eps_w = TURN_SMOOTHING_RADPS
        if v > 30.0 * eps_v + dec_v:
            v -= dec_v
        elif v < -30.0 * eps_v - dec_v:
            v += dec_v
        else:
            v = tanh_decay(v, dec_v, eps_v)
        if w > 30.0 * eps_w + dec_w:
            w -= dec_w
        elif w < -30.0 * eps_w - dec_w:
            w += dec_w
        else:
            w = tanh_decay(w, dec_w, eps_w)
        # D/2, G/2 again.
        arc = half * v
        x += arc * math.cos(psi + quarter * w)
        y += arc * math.sin(psi + quarter * w)
        psi += half * w
        self.x_m = x
        self.y_m = y
        self.heading_rad = psi
        t = self._gyro_half * w * (1.0 - self._coriolis_quarter * v * dt_s) * dt_s
        if t != 0.0:
            k = 1.0 / (1.0 + t * t)
            c = (1.0 - t * t) * k
            sn = 2.0 * t * k
            v, w = c * v + sn * ratio * w, c * w - sn * v / ratio
        # K/2: second half kick with the terrain at the new pose (kept for the next step).
        cos_psi = math.cos(psi)
        sin_psi = math.sin(psi)
        gx, gy, crr, turn_factor = self.terrain.sample(x, y)
        slope = gx * cos_psi + gy * sin_psi
        f = math.sqrt(1.0 + slope * slope)
        sin_pitch = slope / f
        sin_roll = (gy * cos_psi - gx * sin_psi) / (math.sqrt(1.0 + gx * gx + gy * gy) * f)
        self.sin_pitch = sin_pitch
        self.sin_roll = sin_roll
        self._cos_pitch = 1.0 / f
        self.rolling_resistance = crr
        self._turn_factor = turn_factor
        v += half * (drive_v - G_MPS2 * sin_pitch)
        w += half * (drive_w - gravity_w * sin_roll)
        self.accel_mps2 = (v - v0) / dt_s
        self.yaw_accel_radps2 = (w - w0) / dt_s
        self.speed_mps = v
        self.yaw_rate_radps = w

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
