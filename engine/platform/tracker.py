"""Tilt tracking: the command that makes the deck follow the cueing's targets.

The rig's actuators are position-controlled (their drives close a position loop on their
own encoders), so what the engine commands is a set-point; seen from the tilt, each axis
follows its commanded angle c through that loop's first-order lag τ:
``θ̇ = (c − θ)/τ``. The tracker computes c each tick as

    c = r + τ ṙ  −  K_e·(θ − r)  −  K_z·∫(θ − r) dt          (then saturated)

the first two terms inverting the lag for the rate-bounded target r (feedforward), the
last two the feedback, with integral action for what the model leaves out (an actuator
that sags under load, a geometry that is a little off). Saturation: the command stays
within ± ``command_limit_rad`` and moves at most ``command_rate_limit_radps`` (both below
the safety layer's 10° and 3°/s); while it is saturated the integral stops growing in the
direction that deepens the saturation (conditional integration: no windup).

The LQR (paper eq. 13, J = ∫ eᵀQe + uᵀRu dt with e the error of y = [ẍ ÿ θ φ]) chooses
K_e and K_z: on this model a tilt error ε shows as an acceleration-cue error g·ε, so the
weights on ẍ, ÿ and θ, φ add up to one weight on ε per axis, and the design is the discrete
LQR (python-control ``dlqr``, at configuration time only) of the zero-order-hold error
model augmented with the error integral. The PID tracker beside it uses the same
feedforward and saturation with hand-set gains. Tests: tests/engine/platform/test_tracker.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import control
import numpy as np
from numpy.typing import NDArray

from engine.params import G_MPS2, ParamError, validate_ranges
from engine.params import ranged as _p

Array = NDArray[np.float64]
TrackerKind = Literal["lqr", "pid"]
_D = math.radians


@dataclass(frozen=True)
class TrackerParams:
    """The tilt tracker: its model, its LQR weights, the PID gains, its saturation."""

    kind: TrackerKind = "lqr"
    actuator_lag_s: float = _p(
        0.02, "s", 0.0005, 1.0, "time constant of the actuators' own position loop (model)"
    )
    q_accel: float = _p(
        1.0 / 0.2**2, "(m/s²)⁻²", 0.0, 1e9, "LQR weight on the ẍ, ÿ cue errors (eq. 11–13)"
    )
    q_tilt: float = _p(1.0 / _D(2.0) ** 2, "rad⁻²", 0.0, 1e12, "LQR weight on the θ, φ errors")
    q_integral: float = _p(
        1.0 / _D(0.3) ** 2, "(rad·s)⁻²", 0.0, 1e12, "LQR weight on the error integrals"
    )
    r_command: float = _p(
        1.0 / _D(1.0) ** 2, "rad⁻²", 1e-6, 1e12, "LQR weight on the command correction u"
    )
    pid_kp: float = _p(0.5, "1", 0.0, 100.0, "PID: proportional gain on the tilt error")
    pid_ki: float = _p(2.0, "1/s", 0.0, 1000.0, "PID: integral gain")
    pid_kd: float = _p(0.0, "s", 0.0, 1.0, "PID: derivative gain (0: encoder noise)")
    command_limit_rad: float = _p(
        _D(9.8), "rad", 0.01, 0.5, "commanded tilt limit (safety faults at 10°)"
    )
    command_rate_limit_radps: float = _p(
        _D(2.8), "rad/s", 0.001, 0.5, "commanded tilt rate limit (safety faults at 3°/s)"
    )

    def __post_init__(self) -> None:
        validate_ranges(self, "tracker")
        if self.kind not in ("lqr", "pid"):
            raise ParamError(f"tracker.kind must be 'lqr' or 'pid', got {self.kind!r}")


@dataclass(frozen=True)
class TiltGains:
    """Feedback gains of one tilt axis: c = c_ff − k_err·ε − k_int·∫ε − k_rate·ε̇."""

    kind: TrackerKind
    k_err: float
    k_int: float
    k_rate: float
    closed_loop_poles: tuple[complex, ...]

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "k_err": self.k_err,
            "k_int_per_s": self.k_int,
            "k_rate_s": self.k_rate,
            "closed_loop_pole_magnitudes": [abs(p) for p in self.closed_loop_poles],
        }


# -- design (configuration time only) -------------------------------------------------------


def continuous_lqr(a: Array, b: Array, q: Array, r: Array) -> tuple[Array, Array]:
    """(K, S) of the continuous LQR ẋ = Ax + Bu, J = ∫ xᵀQx + uᵀRu; typed ``control.lqr``."""
    k, s, _ = control.lqr(a, b, q, r)
    return np.asarray(k, dtype=float), np.asarray(s, dtype=float)


def discrete_lqr(a: Array, b: Array, q: Array, r: Array) -> tuple[Array, Array, Array]:
    """(K, S, closed-loop poles) of x⁺ = Ax + Bu, J = Σ xᵀQx + uᵀRu; typed ``control.dlqr``."""
    k, s, e = control.dlqr(a, b, q, r)
    return (
        np.asarray(k, dtype=float),
        np.asarray(s, dtype=float),
        np.asarray(e, dtype=complex),
    )


def tilt_error_model(lag_s: float, dt_s: float) -> tuple[Array, Array]:
    """Discrete (A, B) of one axis' error ε = θ − r and its integral z, input u = c − c_ff.

    Exact zero-order hold of θ̇ = (c − θ)/τ for a still target: ε⁺ = a ε + (1 − a) u with
    a = e^(−dt/τ); z⁺ = z + dt·ε.
    """
    a = math.exp(-dt_s / lag_s)
    return np.array([[a, 0.0], [dt_s, 1.0]]), np.array([[1.0 - a], [0.0]])


def design_lqr_gains(params: TrackerParams, dt_s: float) -> TiltGains:
    """The LQR of eq. 13 on the tilt error model: Q on (ε, z) from the y = [ẍ ÿ θ φ] weights.

    An axis' tilt error ε shows as a cue error g·ε in its acceleration channel (ẍ for
    pitch, ÿ for roll) and ε in its tilt channel, so eᵀQ_y e = (g² q_accel + q_tilt) ε².
    """
    a, b = tilt_error_model(params.actuator_lag_s, dt_s)
    q = np.diag([G_MPS2**2 * params.q_accel + params.q_tilt, params.q_integral])
    k, _, poles = discrete_lqr(a, b, q, np.array([[params.r_command]]))
    return TiltGains("lqr", float(k[0, 0]), float(k[0, 1]), 0.0, tuple(complex(p) for p in poles))


def pid_gains(params: TrackerParams, dt_s: float) -> TiltGains:
    """The PID's hand-set gains, with the closed-loop poles they give on the same model."""
    a, b = tilt_error_model(params.actuator_lag_s, dt_s)
    kd_per_tick = params.pid_kd / dt_s
    # With ε̇ ≈ (ε − ε_prev)/dt the loop has a third state ε_prev: poles of the closed loop.
    k = np.array([[params.pid_kp + kd_per_tick, params.pid_ki, -kd_per_tick]])
    a3 = np.zeros((3, 3))
    a3[:2, :2] = a
    a3[2, 0] = 1.0
    b3 = np.vstack([b, [[0.0]]])
    poles = np.linalg.eigvals(a3 - b3 @ k)
    return TiltGains(
        "pid", params.pid_kp, params.pid_ki, params.pid_kd, tuple(complex(p) for p in poles)
    )


def design_gains(params: TrackerParams, dt_s: float) -> TiltGains:
    """The gains for ``params.kind``; refuses a design whose closed loop is unstable."""
    gains = design_lqr_gains(params, dt_s) if params.kind == "lqr" else pid_gains(params, dt_s)
    worst = max(abs(p) for p in gains.closed_loop_poles)
    if not worst < 1.0:
        raise ParamError(
            f"tracker: the {gains.kind} gains give an unstable loop (pole magnitude {worst:.4f})"
        )
    return gains


# -- the tick -------------------------------------------------------------------------------


class TiltTracker:
    """Both axes' commands from targets and measured attitude; real-time safe.

    ``update(r_p, ṙ_p, r_r, ṙ_r, θ, φ)`` returns the commanded (pitch, roll) [rad].
    ``saturated_ticks`` counts ticks on which either axis' command was saturated.
    """

    def __init__(self, params: TrackerParams, gains: TiltGains, dt_s: float) -> None:
        self.params = params
        self.gains = gains
        self.dt_s = dt_s
        self._tau = params.actuator_lag_s
        self._ke = gains.k_err
        self._kz = gains.k_int
        self._kd_dt = gains.k_rate / dt_s
        self._limit = params.command_limit_rad
        self._step = params.command_rate_limit_radps * dt_s
        self.saturated_ticks = 0
        self._state = [0.0] * 6  # per axis: command, integral, previous error

    def reset(self, pitch_rad: float, roll_rad: float) -> None:
        """Start from the measured attitude: commands there, integrals empty."""
        self._state = [pitch_rad, 0.0, 0.0, roll_rad, 0.0, 0.0]

    @property
    def command_rad(self) -> tuple[float, float]:
        s = self._state
        return s[0], s[3]

    def update(
        self,
        target_pitch_rad: float,
        target_pitch_rate_radps: float,
        target_roll_rad: float,
        target_roll_rate_radps: float,
        pitch_rad: float,
        roll_rad: float,
    ) -> tuple[float, float]:
        s = self._state
        cp, sat_p = self._axis(s, 0, target_pitch_rad, target_pitch_rate_radps, pitch_rad)
        cr, sat_r = self._axis(s, 3, target_roll_rad, target_roll_rate_radps, roll_rad)
        if sat_p or sat_r:
            self.saturated_ticks += 1
        return cp, cr

    def _axis(
        self, s: list[float], i: int, r: float, r_rate: float, y: float
    ) -> tuple[float, bool]:
        prev_c = s[i]
        z = s[i + 1]
        e = y - r
        raw = r + self._tau * r_rate - self._ke * e - self._kz * z
        if self._kd_dt:
            raw -= self._kd_dt * (e - s[i + 2])
        limit = self._limit
        c = limit if raw > limit else (-limit if raw < -limit else raw)
        step = self._step
        if c > prev_c + step:
            c = prev_c + step
        elif c < prev_c - step:
            c = prev_c - step
        if c == raw:
            s[i + 1] = z + self.dt_s * e
            saturated = False
        else:
            # Conditional integration: never integrate further into the saturation.
            if (raw > c) == (e > 0.0):
                s[i + 1] = z + self.dt_s * e
            saturated = True
        s[i] = c
        s[i + 2] = e
        return c, saturated


def make_tracker(params: TrackerParams, dt_s: float) -> TiltTracker:
    """Design the gains (python-control, here, once) and build the tracker."""
    return TiltTracker(params, design_gains(params, dt_s), dt_s)
