"""Per-side identification of the rig's rim-equivalent inertia and friction before a session.

As commercial ergometers do for each wheelchair-user combination, the motors run a short
sweep with nobody pushing: per side a spin-up at two force levels to the sweep speed
(0 → 2.5 m/s, Lode Esseda's range), a forward coast-down, a reverse drive and a reverse
coast-down, then a brake to rest. Both sides run at once (they are mechanically independent
on the rig), each advancing through the phases on its own measured speed. Each side is then
fitted to ``F_motor = m·a + F_c·sgn(v) + b·v`` by linear least squares.

The fit uses the modulating-function (integrated) form rather than differentiated encoder
positions: over windows of length T, with φ = sin²(πt/T) (φ and φ' vanish at both ends),
integration by parts turns ``∫φ·m·a`` into ``m·∫φ''·p`` and ``∫φ·b·v`` into ``−b·∫φ'·p``, so
only positions enter, nothing is differentiated, and the torque steps need no exclusion
zone. Measured over seeds 0-7 (16 sides): a Savitzky-Golay fit (101 samples, cubic) on all
samples errs by up to 1.8 % in mass, because it smears each torque step over its window;
with the samples near the steps dropped it reaches 0.20 % in mass and 0.08 N in Coulomb
friction, the integrated form 0.24 % and 0.07 N with no exclusion zones to tune.
The applied force is the command through the nominal motor lag.
Values come with standard uncertainties from the residual covariance, and implausible
results raise :class:`CalibrationError` with a one-line reason.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.base import RigCommand, RigDriver
from engine.params import RigParams

FloatArray = npt.NDArray[np.float64]

SWEEP_SPEED_MPS = 2.5
"""Top of the calibration sweep (Lode Esseda: 0 → 2.5 m/s)."""
MASS_RANGE_KG = (0.3, 50.0)
MAX_RELATIVE_MASS_STD = 0.05

# The sweep, per side (phase order in _SidePhases): rim forces [N], speeds [m/s], times [s].
_SPINUP_LOW_N = 15.0
_SPINUP_LOW_UNTIL_MPS = 1.2
_SPINUP_HIGH_N = 30.0
_COAST_S = 1.5
_REVERSE_N = -20.0
_REVERSE_UNTIL_MPS = -0.8
_REVERSE_COAST_S = 0.8
_BRAKE_N = 15.0
_SETTLE_S = 0.2
_PHASE_TIMEOUT_S = 6.0
_OVERSPEED_MPS = SWEEP_SPEED_MPS + 1.0
_SPEED_BASE_TICKS = 10
_WINDOW_S = 0.1
_MIN_FIT_SPEED_MPS = 0.05


class CalibrationError(RuntimeError):
    """The calibration could not produce a plausible result; the message says why."""


@dataclass(frozen=True)
class SideCalibration:
    """Identified rim-equivalent inertia and friction of one side, with standard errors."""

    mass_kg: float
    mass_std_kg: float
    coulomb_n: float
    coulomb_std_n: float
    viscous_nspm: float
    viscous_std_nspm: float
    rms_residual_n: float


@dataclass(frozen=True)
class CalibrationResult:
    """Both sides' calibration and the sweep's duration [s]."""

    left: SideCalibration
    right: SideCalibration
    duration_s: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "left": asdict(self.left),
            "right": asdict(self.right),
            "duration_s": self.duration_s,
        }


class _SidePhases:
    """One side's sweep: which rim force to command now, given its measured speed."""

    def __init__(self, side: str) -> None:
        self.side = side
        self.phase = 0
        self.phase_start_s = 0.0
        self.done = False

    def force_n(self, t_s: float, v_mps: float) -> float:
        elapsed = t_s - self.phase_start_s
        phase = self.phase
        advance = (
            (phase == 0 and v_mps >= _SPINUP_LOW_UNTIL_MPS)
            or (phase == 1 and v_mps >= SWEEP_SPEED_MPS)
            or (phase == 2 and elapsed >= _COAST_S)
            or (phase == 3 and v_mps <= _REVERSE_UNTIL_MPS)
            or (phase == 4 and elapsed >= _REVERSE_COAST_S)
            or (phase == 5 and v_mps >= 0.0)
            or (phase == 6 and elapsed >= _SETTLE_S)
        )
        if advance:
            self.phase += 1
            self.phase_start_s = t_s
            phase, elapsed = self.phase, 0.0
        if phase >= 7:
            self.done = True
            return 0.0
        if elapsed > _PHASE_TIMEOUT_S:
            if phase <= 1:
                raise CalibrationError(
                    f"{self.side} wheel did not reach {SWEEP_SPEED_MPS:g} m/s within "
                    f"{_PHASE_TIMEOUT_S:g} s (blocked wheel or brake on?)"
                )
            raise CalibrationError(f"{self.side} wheel: calibration phase {phase} timed out")
        return (_SPINUP_LOW_N, _SPINUP_HIGH_N, 0.0, _REVERSE_N, 0.0, _BRAKE_N, 0.0)[phase]


def run_calibration(
    driver: RigDriver,
    rig: RigParams,
    wheel_radius_m: float,
    rate_hz: float = 1000.0,
    clock: Callable[[], float] | None = None,
    abort: Callable[[], str] | None = None,
) -> CalibrationResult:
    """Run the sweep on ``driver`` and identify both sides; the motors end at zero torque.

    With ``clock`` None the sweep runs headless in simulated time (t = k/rate); otherwise it
    is paced by ``clock`` [s]. Each tick calls ``driver.read(t)`` then ``driver.write(cmd)``,
    as the control loop does. ``wheel_radius_m`` is checked only: the rim-equivalent model
    needs no wheel geometry (it is identified, not computed). ``abort`` is polled every
    tick (the live loop passes its e-stop/stop check); a non-empty reason stops the sweep
    with the motors at zero and raises :class:`CalibrationError`.
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
    if not (math.isfinite(wheel_radius_m) and wheel_radius_m > 0.0):
        raise ValueError(f"wheel_radius_m must be positive, got {wheel_radius_m!r}")
    try:
        t, p_l, p_r, f_l, f_r = _sweep(driver, rig, rate_hz, clock, abort)
    finally:
        driver.safe_stop()
    lag_s = rig.motor_lag_s
    left = _identify("left", t, p_l, f_l, lag_s)
    right = _identify("right", t, p_r, f_r, lag_s)
    return CalibrationResult(left, right, float(t[-1] - t[0]))


def _sweep(
    driver: RigDriver,
    rig: RigParams,
    rate_hz: float,
    clock: Callable[[], float] | None,
    abort: Callable[[], str] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Drive the sweep; returns times, rim positions and commanded rim forces per tick."""
    step_m = rig.encoder_step_m
    torque_per_n = 1.0 / rig.rim_force_per_motor_torque_per_m
    period_s = 1.0 / rate_hz
    max_ticks = int(7 * _PHASE_TIMEOUT_S * rate_hz) + 1
    sides = (_SidePhases("left"), _SidePhases("right"))
    times: list[float] = []
    pos: tuple[list[float], list[float]] = ([], [])
    forces: tuple[list[float], list[float]] = ([], [])
    t0 = clock() if clock is not None else 0.0
    base = _SPEED_BASE_TICKS
    for k in range(max_ticks):
        t_s = k * period_s if clock is None else _wait_until(clock, t0 + k * period_s) - t0
        sensors = driver.read(t_s if clock is None else t0 + t_s)
        if sensors.estop_pressed:
            raise CalibrationError("e-stop pressed during calibration")
        if sensors.fault:
            raise CalibrationError(f"rig fault during calibration: {sensors.fault}")
        if abort is not None:
            reason = abort()
            if reason:
                raise CalibrationError(f"calibration aborted: {reason}")
        times.append(t_s)
        cmd = [0.0, 0.0]
        counts = (sensors.encoder_left_counts, sensors.encoder_right_counts)
        for i, phases in enumerate(sides):
            p = counts[i] * step_m
            pos[i].append(p)
            j = max(0, k - base)
            span = t_s - times[j]
            v = (p - pos[i][j]) / span if span > 0.0 else 0.0
            if abs(v) > _OVERSPEED_MPS:
                raise CalibrationError(f"{phases.side} wheel overspeed ({v:.2f} m/s)")
            force = phases.force_n(t_s, v)
            forces[i].append(force)
            cmd[i] = force * torque_per_n
        if sides[0].done and sides[1].done:
            break
        driver.write(RigCommand(cmd[0], cmd[1]))
    else:
        raise CalibrationError("calibration did not finish in its time budget")
    arrays = (times, pos[0], pos[1], forces[0], forces[1])
    t, p_l, p_r, f_l, f_r = (np.asarray(a, dtype=np.float64) for a in arrays)
    return t, p_l, p_r, f_l, f_r


def _wait_until(clock: Callable[[], float], deadline_s: float) -> float:
    now = clock()
    while now < deadline_s:
        if deadline_s - now > 0.002:
            time.sleep(0.001)
        now = clock()
    return now


def _applied_force(t: FloatArray, commanded: FloatArray, lag_s: float) -> FloatArray:
    """Mean rim force over each interval [t_k, t_k+1): the command through the motor lag."""
    dt = np.diff(t)
    cmd = commanded[:-1]
    if lag_s <= 0.0:
        return cmd.copy()
    decay = np.exp(-dt / lag_s)
    mean = np.empty_like(cmd)
    produced = 0.0
    for k in range(cmd.size):  # one pass, configure-time only
        d = produced - cmd[k]
        mean[k] = cmd[k] + d * lag_s * (1.0 - decay[k]) / dt[k]
        produced = cmd[k] + d * decay[k]
    return mean


def _identify(
    side: str, t: FloatArray, p: FloatArray, commanded: FloatArray, lag_s: float
) -> SideCalibration:
    force = _applied_force(t, commanded, lag_s)
    t_mid = 0.5 * (t[:-1] + t[1:])
    dt = np.diff(t)
    v_mid = np.diff(p) / dt
    rows: list[list[float]] = []
    rhs: list[float] = []
    start = 0
    while True:
        stop = int(np.searchsorted(t, t[start] + _WINDOW_S))
        if stop >= t.size:
            break
        seg = slice(start, stop + 1)
        tau = t[seg] - t[start]
        length = tau[-1]
        w = np.pi / length
        # Trapezoid weights on the samples; phi and phi' vanish at both ends.
        weights = np.gradient(tau) if tau.size > 2 else np.full(tau.size, length / 2)
        weights[0] = 0.5 * (tau[1] - tau[0])
        weights[-1] = 0.5 * (tau[-1] - tau[-2])
        d2phi = 2.0 * w * w * np.cos(2.0 * w * tau)
        dphi = w * np.sin(2.0 * w * tau)
        mid = slice(start, stop)
        phi_mid = np.sin(w * (t_mid[mid] - t[start])) ** 2
        v_seg = v_mid[mid]
        p_seg = p[seg] - p[start]
        start = stop
        if np.min(np.abs(v_seg)) < _MIN_FIT_SPEED_MPS or np.ptp(np.sign(v_seg)) > 0:
            continue  # Coulomb friction through zero speed is not sgn(v)
        norm = float(np.sum(phi_mid * dt[mid]))
        rows.append(
            [
                float(np.sum(d2phi * p_seg * weights)) / norm,
                float(np.sign(v_seg[0])),
                -float(np.sum(dphi * p_seg * weights)) / norm,
            ]
        )
        rhs.append(float(np.sum(phi_mid * force[mid] * dt[mid])) / norm)
    if len(rows) < 6:
        raise CalibrationError(f"{side} wheel: too little motion to identify ({len(rows)} windows)")
    a = np.asarray(rows)
    y = np.asarray(rhs)
    theta, *_ = np.linalg.lstsq(a, y, rcond=None)
    resid = y - a @ theta
    dof = max(len(rows) - 3, 1)
    sigma2 = float(resid @ resid) / dof
    cov = sigma2 * np.linalg.inv(a.T @ a)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    result = SideCalibration(
        mass_kg=float(theta[0]),
        mass_std_kg=float(std[0]),
        coulomb_n=float(theta[1]),
        coulomb_std_n=float(std[1]),
        viscous_nspm=float(theta[2]),
        viscous_std_nspm=float(std[2]),
        rms_residual_n=math.sqrt(float(resid @ resid) / len(rows)),
    )
    check_plausible(side, result)
    return result


def check_plausible(side: str, cal: SideCalibration) -> None:
    """Raise :class:`CalibrationError` if ``cal`` is not a rig a session may run on."""
    lo, hi = MASS_RANGE_KG
    if not all(math.isfinite(x) for x in asdict(cal).values()):
        raise CalibrationError(f"{side} wheel: identification is not finite")
    if not lo <= cal.mass_kg <= hi:
        raise CalibrationError(
            f"{side} wheel: mass {cal.mass_kg:.3g} kg is outside {lo:g}-{hi:g} kg"
        )
    if cal.coulomb_n < 0.0 or cal.viscous_nspm < 0.0:
        raise CalibrationError(
            f"{side} wheel: negative friction (Coulomb {cal.coulomb_n:.3g} N, "
            f"viscous {cal.viscous_nspm:.3g} N·s/m)"
        )
    if cal.mass_std_kg > MAX_RELATIVE_MASS_STD * cal.mass_kg:
        raise CalibrationError(
            f"{side} wheel: mass uncertainty {100 * cal.mass_std_kg / cal.mass_kg:.1f} % "
            f"exceeds {100 * MAX_RELATIVE_MASS_STD:g} %"
        )
