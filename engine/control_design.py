"""Controller and observer design with python-control, run once at configuration time.

Nothing here runs inside the loop: each function turns physical parameters (the rig's
calibrated rim mass, the motor lag, the loop period, a bandwidth) into plain-float gains
that the real-time classes in :mod:`engine.speed_control` and :mod:`engine.observer` use.
python-control's variadic calls are wrapped in typed functions so that the rest of the
engine never touches them.

Models (per side, at the rim, SI):
- speed loop: m ė = F,  τ Ḟ = u − F  (rim mass m, motor force F lagging the command u);
- force observer: p̈ = (F_hand + F_known)/m with F_hand a random walk, position measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import control
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # annotations only: observer.py is compiled and imports this module
    from engine.observer import RimModel
    from engine.params import SimParams

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LqrGains:
    """u_fb = −(k_int·∫e dt + k_err·e + k_force·F_fb); e = v − w [m/s], F_fb [N]."""

    k_int: float
    k_err: float
    k_force: float
    closed_loop_poles: tuple[complex, ...]
    bandwidth_hz: float

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": "lqr",
            "k_int_n_per_m": self.k_int,
            "k_err_n_per_mps": self.k_err,
            "k_force": self.k_force,
            "closed_loop_pole_magnitudes": [abs(p) for p in self.closed_loop_poles],
            "bandwidth_hz": self.bandwidth_hz,
        }


@dataclass(frozen=True)
class PidGains:
    """u_fb = kp·e + ki·∫e dt + kd·ė on the speed error e = w − v [m/s]."""

    kp: float
    ki: float
    kd: float
    crossover_hz: float
    phase_margin_deg: float
    gain_margin_db: float

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": "pid",
            "kp_n_per_mps": self.kp,
            "ki_n_per_m": self.ki,
            "kd_ns2_per_m": self.kd,
            "crossover_hz": self.crossover_hz,
            "phase_margin_deg": self.phase_margin_deg,
            "gain_margin_db": self.gain_margin_db,
        }


@dataclass(frozen=True)
class ObserverGains:
    """Current-estimator gains for the state (p [m], v [m/s], F_hand [N], Ḟ_hand [N/s])."""

    l_pos: float
    l_vel: float
    l_force: float
    poles: tuple[complex, ...]
    l_rate: float = 0.0

    @property
    def stable(self) -> bool:
        return all(abs(p) < 1.0 for p in self.poles)

    def to_dict(self) -> dict[str, object]:
        return {
            "l_pos": self.l_pos,
            "l_vel_per_s": self.l_vel,
            "l_force_n_per_m": self.l_force,
            "l_rate_n_per_s_m": self.l_rate,
            "pole_magnitudes": [abs(p) for p in self.poles],
        }


def scalar_lqr_cost(q: float, r: float) -> float:
    """Continuous scalar LQR for ẋ = u: Riccati solution S = √(q r), gain K = √(q/r).

    Used by the tests as the hand-derived reference for :func:`continuous_lqr`.
    """
    return math.sqrt(q * r)


def continuous_lqr(a: Array, b: Array, q: Array, r: Array) -> tuple[Array, Array]:
    """(K, S) of the continuous LQR, typed wrapper over ``control.lqr``."""
    k, s, _ = control.lqr(a, b, q, r)
    return np.asarray(k, dtype=float), np.asarray(s, dtype=float)


def _speed_plant(mass_kg: float, lag_s: float, dt_s: float) -> tuple[Array, Array, bool]:
    """Discrete (A, B) of the error plant, with the motor-lag state when it matters."""
    with_lag = lag_s > 0.05 * dt_s
    if with_lag:
        a = np.array([[0.0, 1.0 / mass_kg], [0.0, -1.0 / lag_s]])
        b = np.array([[0.0], [1.0 / lag_s]])
    else:
        a = np.array([[0.0]])
        b = np.array([[1.0 / mass_kg]])
    sysd = control.c2d(control.ss(a, b, np.eye(a.shape[0]), 0.0), dt_s, method="zoh")
    return np.asarray(sysd.A, dtype=float), np.asarray(sysd.B, dtype=float), with_lag


def design_speed_lqr(mass_kg: float, lag_s: float, dt_s: float, bandwidth_hz: float) -> LqrGains:
    """Discrete LQR with integral action for the roller speed loop.

    State x = [∫e dt, e, F_fb] (the last only when the motor lag is significant). The
    weights put the closed loop near ``bandwidth_hz``: for m ė = u alone, q_e = (m ω)² with
    r = 1 gives the pole at −ω; the integral weight (m ω²/2)² adds a slower integral pole.
    """
    ad, bd, with_lag = _speed_plant(mass_kg, lag_s, dt_s)
    n = ad.shape[0]
    # Augment with the discrete integral z_{k+1} = z_k + dt·e_k.
    a_aug = np.zeros((n + 1, n + 1))
    a_aug[0, 0] = 1.0
    a_aug[0, 1] = dt_s
    a_aug[1:, 1:] = ad
    b_aug = np.vstack([np.zeros((1, 1)), bd])
    omega = 2.0 * math.pi * bandwidth_hz
    q = np.zeros((n + 1, n + 1))
    q[0, 0] = (mass_kg * omega**2 / 2.0) ** 2
    q[1, 1] = (mass_kg * omega) ** 2
    k, _, poles = control.dlqr(a_aug, b_aug, q, np.array([[1.0]]))
    k = np.asarray(k, dtype=float).ravel()
    k_force = float(k[2]) if with_lag else 0.0
    cl = tuple(complex(p) for p in np.atleast_1d(poles))
    # Dominant closed-loop bandwidth from the slowest pole's continuous equivalent.
    slowest = max(abs(p) for p in cl)
    bw = -math.log(slowest) / dt_s / (2.0 * math.pi) if 0.0 < slowest < 1.0 else 0.0
    return LqrGains(float(k[0]), float(k[1]), k_force, cl, bw)


def _pid_margins(
    mass_kg: float, lag_s: float, dt_s: float, kp: float, ki: float
) -> tuple[float, float, float]:
    """(gain margin dB, phase margin deg, crossover Hz) of the PI loop with lag and delay."""
    s = control.tf("s")
    plant = 1.0 / (mass_kg * s)
    if lag_s > 0.0:
        plant = plant / (lag_s * s + 1.0)
    num, den = control.pade(1.5 * dt_s, 2)  # ZOH (½ period) + computation (one period)
    loop = (kp + ki / s) * plant * control.tf(num, den)
    gm, pm, _, wc = control.margin(loop)
    gm_db = 20.0 * math.log10(gm) if math.isfinite(gm) and gm > 0 else math.inf
    return gm_db, float(pm), float(wc) / (2.0 * math.pi)


def design_speed_pid(
    mass_kg: float,
    lag_s: float,
    dt_s: float,
    bandwidth_hz: float,
    min_phase_margin_deg: float = 50.0,
) -> PidGains:
    """PI speed controller: kp = m ω_c, ki = kp ω_c / 5, backed off until the phase margin
    (computed by python-control with the motor lag and the sampling delay) reaches the
    minimum. The derivative gain stays 0: differentiating an encoder-derived speed at 1 kHz
    only amplifies quantisation noise.
    """
    fc = bandwidth_hz
    for _ in range(40):
        omega = 2.0 * math.pi * fc
        kp = mass_kg * omega
        ki = kp * omega / 5.0
        gm_db, pm, wc_hz = _pid_margins(mass_kg, lag_s, dt_s, kp, ki)
        if pm >= min_phase_margin_deg and gm_db >= 6.0:
            return PidGains(kp, ki, 0.0, wc_hz, pm, gm_db)
        fc *= 0.9
    raise ValueError(
        f"no PI gains reach {min_phase_margin_deg:g}° phase margin at {bandwidth_hz:g} Hz"
    )


def _observer_model(mass_kg: float, dt_s: float) -> tuple[Array, Array]:
    """Discrete (A, G) of the rim with the hand force as an integrated random walk.

    State (p, v, F_hand, Ḟ_hand); over one period the hand force ramps, F(t) = F + Ḟ t, and
    a white jerk w (held over the period) drives Ḟ: the exact ZOH discretisation.
    """
    h = dt_s
    m = mass_kg
    a = np.array(
        [
            [1.0, h, h**2 / (2.0 * m), h**3 / (6.0 * m)],
            [0.0, 1.0, h / m, h**2 / (2.0 * m)],
            [0.0, 0.0, 1.0, h],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    g = np.array([[h**4 / (24.0 * m)], [h**3 / (6.0 * m)], [h**2 / 2.0], [h]])
    return a, g


def design_force_observer(
    mass_kg: float,
    dt_s: float,
    bandwidth_hz: float,
    position_noise_m: float = 1e-5,
) -> ObserverGains:
    """Stationary Kalman filter (python-control ``dlqe``) for (p, v, F_hand, Ḟ_hand).

    The hand force is modelled as an integrated random walk (a ramp whose slope wanders),
    so a smoothly rising push is tracked without the lag of a random-walk force model.
    The measurement is the encoder position with noise σ = ``position_noise_m``
    (quantisation and jitter). The jerk intensity q sets the bandwidth: for the
    continuous chain d⁴p/dt⁴ = w/m the Kalman poles lie on a Butterworth pattern of
    radius ω = (q / (m² r_c))^(1/8), r_c = σ² dt, so q = m² r_c ω⁸ with ω = 2π·bandwidth.
    Returned are the *current-estimator* gains M = A⁻¹ L (correct after predicting) and
    the poles of its error dynamics (I − M C) A.
    """
    a, g = _observer_model(mass_kg, dt_s)
    c = np.array([[1.0, 0.0, 0.0, 0.0]])
    omega = 2.0 * math.pi * bandwidth_hz
    r = position_noise_m**2
    q_cont = mass_kg**2 * (r * dt_s) * omega**8
    # Process covariance of the white jerk held over a period (variance q/dt), as a full,
    # exactly symmetric matrix with G = I; both covariances scaled by 1/r (same gain).
    qd = g @ g.T * (q_cont / dt_s / r)
    qd = 0.5 * (qd + qd.T)
    l_pred, _, _ = control.dlqe(a, np.eye(4), c, qd, np.array([[1.0]]))
    gains = np.linalg.solve(a, np.asarray(l_pred, dtype=float)).ravel()
    closed = np.linalg.eigvals((np.eye(4) - np.outer(gains, c)) @ a)
    return ObserverGains(
        float(gains[0]),
        float(gains[1]),
        float(gains[2]),
        tuple(complex(p) for p in closed),
        float(gains[3]),
    )


@dataclass(frozen=True)
class RendererDesign:
    """The haptic renderer's designed gains for one pair of rims (plain data: it crosses
    from the design process; defined here, not in the compiled engine/haptics.py, whose
    frozen dataclasses do not unpickle)."""

    observer: ObserverGains
    left: LqrGains | PidGains
    right: LqrGains | PidGains


def design_renderer(params: SimParams, rim_left: RimModel, rim_right: RimModel) -> RendererDesign:
    """Design the force observer and both speed controllers (python-control; configure
    time, ~5–10 ms, never in a tick)."""
    ctl = params.control
    dt = ctl.period_s
    lag = params.rig.motor_lag_s
    observer = design_force_observer(
        0.5 * (rim_left.mass_kg + rim_right.mass_kg), dt, ctl.observer_bandwidth_hz
    )

    def controller(mass_kg: float) -> LqrGains | PidGains:
        if ctl.controller == "pid":
            return design_speed_pid(mass_kg, lag, dt, ctl.speed_bandwidth_hz)
        return design_speed_lqr(mass_kg, lag, dt, ctl.speed_bandwidth_hz)

    return RendererDesign(observer, controller(rim_left.mass_kg), controller(rim_right.mass_kg))
