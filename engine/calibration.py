"""Per-side identification of the rig's rim-equivalent inertia and friction before a session.

As commercial ergometers do for each wheelchair-user combination, the motors run a short
sweep with nobody pushing: per side a spin-up at two force levels to the sweep speed
(0 → 2.5 m/s, Lode Esseda's range), a forward coast-down, a reverse drive and a reverse
coast-down, then a brake to rest. Both sides run at once (they are mechanically independent
on the rig), each advancing through the phases on its own measured speed. Each side is then
fitted to ``F_motor = m·a + F_c·sgn(v) + b·v`` by linear least squares.

The fit is an exact discrete balance of momentum, so only positions enter and nothing is
differentiated: with v̄_k = (p_k+1 − p_k)/Δt the mean speed over tick k, v̄_k − v̄_k−1 is the
integral of the acceleration against the hat function at t_k, so over a window with weights
ψ_k = sin²(πt_k/T) (zero at both ends)
``m·Σ ψ_k(v̄_k − v̄_k−1) = Σ ψ̄_k Δt·(F̄_k − F_c·sgn v − b·v̄_k)``, ψ̄_k the mean of ψ over
tick k, F̄_k the mean rim force over it. This has no quadrature error (the sinusoidal
modulating-function form with trapezoid integrals had a −(2πΔt/T)²/12 bias in mass,
−0.03 % at T = 0.1 s) and the torque steps need no exclusion zone.

F̄_k comes from the drive's reported torque, not the command alone: the command through the
nominal motor lag gives the smooth part (its exact mean over the tick), and the reported
torque at the tick's end minus that lag model's end value adds what the drive produced on
top of it (its ripple). The ripple was the dominant error: σ = 0.002 × limit is 0.73 N at the
rim per 1 ms tick, and from the command alone it left errors of up to 0.07 N in Coulomb
friction and 0.3 % in mass over seeds 0-15. Using the reading at the tick's *start* (the lag
response from it toward the command) recovers only 79 % of it (the reading carries the
ripple of the tick just ended); the reading at the tick's end carries the tick's own.
Measured over seeds 0-15 (32 sides), worst errors in mass, Coulomb and viscous friction:
command through the lag with 0.1 s sinusoidal windows 0.37 %, 0.068 N, 0.058 N·s/m;
start-of-tick reading 0.11 %, 0.015 N, 0.014 N·s/m; end-of-tick reading 0.052 %, 0.005 N,
0.003 N·s/m; plus the exact discrete form 0.020 %, 0.005 N, 0.0025 N·s/m; plus 0.2 s
windows 0.004 %, 0.0010 N, 0.0007 N·s/m. The reported uncertainties cover the errors
(rms error/std 0.85-1.03, largest 2.3 over the 32 sides). A plant lag 50 % off the nominal
one (1 or 3 ms) costs little (Coulomb ≤ 3 mN): the reading carries the true lag state.
Below 1 kHz the sim plant takes several substeps per tick and the reading shows only the
last one's ripple, so at 500 Hz the errors are back at the command-only level (0.1 N).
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

from drivers.base import RigCommand, RigDriver, RigSensors
from engine.observer import RimModel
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
_WINDOW_S = 0.2
"""Length of the fit's windows [s]: 0.05 / 0.1 / 0.2 / 0.3 s gave worst Coulomb errors of
12 / 5 / 1.0 / 0.6 mN (encoder noise weighs less in longer windows, fewer fit between zeros)."""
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

    def rim_models(self) -> tuple[RimModel, RimModel]:
        """(left, right) rim models for the observer and the feedforward."""
        return (
            RimModel(self.left.mass_kg, self.left.coulomb_n, self.left.viscous_nspm),
            RimModel(self.right.mass_kg, self.right.coulomb_n, self.right.viscous_nspm),
        )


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


@dataclass(frozen=True)
class SweepData:
    """What a sweep recorded, per new sample: times [s], rim positions [m] (left, right),
    commanded rim forces [N] (left, right) and the rim forces the drives reported [N]."""

    t_s: FloatArray
    pos_left_m: FloatArray
    pos_right_m: FloatArray
    force_left_n: FloatArray
    force_right_n: FloatArray
    reported_left_n: FloatArray
    reported_right_n: FloatArray


class CalibrationSweep:
    """The sweep as a lifecycle phase: one :meth:`step` per tick of whichever loop owns
    time (the live loop under its supervisor, or :func:`run_calibration` headless).

    ``step`` is cheap (a few list appends) and real-time safe; it raises
    :class:`CalibrationError` for a wheel that overspeeds or a phase that times out. It
    does not check e-stops, faults or heartbeats: the live loop's supervisor does, every
    tick of the sweep as of every other phase. The fit (:func:`fit_sweep`) is the slow
    part and runs off the real-time thread.
    """

    def __init__(self, rig: RigParams, rate_hz: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
        self._step_m = rig.encoder_step_m
        self._torque_per_n = 1.0 / rig.rim_force_per_motor_torque_per_m
        self._force_per_torque = rig.rim_force_per_motor_torque_per_m
        self.max_ticks = int(7 * _PHASE_TIMEOUT_S * rate_hz) + 1
        self._sides = (_SidePhases("left"), _SidePhases("right"))
        self._times: list[float] = []
        self._pos: tuple[list[float], list[float]] = ([], [])
        self._forces: tuple[list[float], list[float]] = ([], [])
        self._reported: tuple[list[float], list[float]] = ([], [])
        self._t0: float | None = None
        self._last_seq = -1
        self.ticks = 0
        self.done = False
        self.speed_mps = (0.0, 0.0)
        """Each rim's speed over the last 10 new samples, at their own times [m/s]: the
        speed the supervisor checks during the sweep (a per-tick count difference swings
        with every repeated serial reading)."""

    def step(self, t_s: float, sensors: RigSensors) -> RigCommand:
        """The command for this tick, given its reading (zero torque once done)."""
        if self.done:
            return _ZERO
        if self._t0 is None:
            self._t0 = t_s
        t0 = self._t0
        self.ticks += 1
        if self.ticks > self.max_ticks:
            raise CalibrationError("calibration did not finish in its time budget")
        elapsed_s = t_s - t0
        times = self._times
        # The sample's own time (a serial board's reading can be a tick or two old). Over a
        # serial link a tick can read the same STATE as the tick before (the next one has
        # not arrived yet): only a new sample enters the fit and the speed estimate; a
        # repeated one would be a tick with no motion and ~0 s long.
        sample_s = sensors.t_s - t0
        if not math.isfinite(sample_s):
            sample_s = elapsed_s
        fresh = not times or (sensors.seq != self._last_seq and sample_s > times[-1])
        if fresh:
            self._last_seq = sensors.seq
            times.append(sample_s)
            self._reported[0].append(sensors.motor_left_torque_nm * self._force_per_torque)
            self._reported[1].append(sensors.motor_right_torque_nm * self._force_per_torque)
        n = len(times)
        counts = (sensors.encoder_left_counts, sensors.encoder_right_counts)
        cmd = [0.0, 0.0]
        speeds = [0.0, 0.0]
        for i, phases in enumerate(self._sides):
            pos = self._pos[i]
            if fresh:
                pos.append(counts[i] * self._step_m)
            j = max(0, n - 1 - _SPEED_BASE_TICKS)
            span = times[-1] - times[j]
            v = (pos[-1] - pos[j]) / span if span > 0.0 else 0.0
            speeds[i] = v
            if abs(v) > _OVERSPEED_MPS:
                raise CalibrationError(f"{phases.side} wheel overspeed ({v:.2f} m/s)")
            force = phases.force_n(elapsed_s, v)
            if fresh:  # the command that starts with this sample (see _applied_force)
                self._forces[i].append(force)
            cmd[i] = force * self._torque_per_n
        self.speed_mps = (speeds[0], speeds[1])
        if self._sides[0].done and self._sides[1].done:
            self.done = True
            return _ZERO
        return RigCommand(cmd[0], cmd[1])

    @property
    def speed_ready(self) -> bool:
        """True once :attr:`speed_mps` spans its full base of new samples. Before that it
        is 0 or a one-sample difference: a loop that arms on rollers still coasting from an
        e-stop must check the first ticks with its own warm estimate (seen: 0 → 0.9 m/s in
        the first 20 ms read as a 44 m/s² acceleration)."""
        return len(self._times) > _SPEED_BASE_TICKS

    def data(self) -> SweepData:
        """The recorded sweep (call once :attr:`done`)."""
        arrays = (
            self._times,
            *self._pos,
            *self._forces,
            *self._reported,
        )
        return SweepData(*(np.asarray(a, dtype=np.float64) for a in arrays))


_ZERO = RigCommand(0.0, 0.0)


def fit_sweep(data: SweepData, rig: RigParams) -> CalibrationResult:
    """Identify both sides from a finished sweep (slow: configure time, off the tick)."""
    t = data.t_s
    lag_s, limit_n = rig.motor_lag_s, rig.rim_force_limit_n
    try:
        left = _identify(
            "left",
            t,
            data.pos_left_m,
            _applied_force(t, data.force_left_n, data.reported_left_n, lag_s, limit_n),
        )
        right = _identify(
            "right",
            t,
            data.pos_right_m,
            _applied_force(t, data.force_right_n, data.reported_right_n, lag_s, limit_n),
        )
    except np.linalg.LinAlgError as exc:
        raise CalibrationError(f"the sweep's data could not be fitted ({exc})") from None
    return CalibrationResult(left, right, float(t[-1] - t[0]))


def run_calibration(
    driver: RigDriver,
    rig: RigParams,
    wheel_radius_m: float,
    rate_hz: float = 1000.0,
    clock: Callable[[], float] | None = None,
    abort: Callable[[], str] | None = None,
) -> CalibrationResult:
    """Run the sweep on ``driver`` and identify both sides; the motors end at zero torque.

    The headless (and stand-alone) form of the phase the live loop steps itself. With
    ``clock`` None the sweep runs in simulated time (t = k/rate); otherwise it is paced by
    ``clock`` [s]. Each tick calls ``driver.read(t)`` then ``driver.write(cmd)``, as the
    control loop does. ``wheel_radius_m`` is checked only: the rim-equivalent model needs
    no wheel geometry (it is identified, not computed). With no supervisor here, an e-stop
    or a driver fault in a reading ends the sweep, and so does a non-empty reason from
    ``abort`` (polled every tick); each raises :class:`CalibrationError`.
    """
    if not (math.isfinite(wheel_radius_m) and wheel_radius_m > 0.0):
        raise ValueError(f"wheel_radius_m must be positive, got {wheel_radius_m!r}")
    sweep = CalibrationSweep(rig, rate_hz)
    period_s = 1.0 / rate_hz
    try:
        t0 = clock() if clock is not None else 0.0
        k = 0
        while not sweep.done:
            t_s = k * period_s if clock is None else _wait_until(clock, t0 + k * period_s)
            k += 1
            sensors = driver.read(t_s)
            if sensors.estop_pressed:
                raise CalibrationError("e-stop pressed during calibration")
            if sensors.fault:
                raise CalibrationError(f"rig fault during calibration: {sensors.fault}")
            if abort is not None:
                reason = abort()
                if reason:
                    raise CalibrationError(f"calibration aborted: {reason}")
            command = sweep.step(t_s, sensors)
            if not sweep.done:
                driver.write(command)
    finally:
        driver.safe_stop()
    return fit_sweep(sweep.data(), rig)


_SPIN_S = 0.00015
"""Busy-wait only the last 150 µs before a deadline: the live loop runs this at SCHED_FIFO,
where spinning whole periods would hit the kernel's real-time throttling (95 % of each
second) and stall the process for 50 ms at a time."""


def _wait_until(clock: Callable[[], float], deadline_s: float) -> float:
    now = clock()
    remaining = deadline_s - now - _SPIN_S
    if remaining > 0.0:
        time.sleep(remaining)
        now = clock()
    while now < deadline_s:
        now = clock()
    return now


def _applied_force(
    t: FloatArray, commanded: FloatArray, reported: FloatArray, lag_s: float, limit_n: float
) -> FloatArray:
    """Mean rim force over each tick [t_k, t_k+1) [N].

    The command (clamped as the drive clamps it) through the first-order lag, started from
    the drive's first reading, gives the lag state τ_k and its exact mean over the tick,
    c + (τ_k − c)·(λ/Δt)(1 − e^(−Δt/λ)); the drive's reading at t_k+1 minus τ_k+1 is what it
    produced beyond that model over the tick (ripple) and is added.
    """
    dt = np.diff(t)
    cmd = np.clip(commanded[:-1], -limit_n, limit_n)
    if lag_s > 0.0:
        decay = np.exp(-dt / lag_s)
        mean_frac = lag_s * (1.0 - decay) / dt
    else:
        decay = mean_frac = np.zeros_like(dt)
    tau = np.empty_like(reported)
    tau[0] = reported[0]
    state = float(reported[0])
    for k in range(cmd.size):  # one pass, configure-time only
        state = float(cmd[k] + (state - cmd[k]) * decay[k])
        tau[k + 1] = state
    mean: FloatArray = cmd + (tau[:-1] - cmd) * mean_frac + (reported[1:] - tau[1:])
    return mean


def _identify(side: str, t: FloatArray, p: FloatArray, force: FloatArray) -> SideCalibration:
    """Fit ``m·a = F − F_c·sgn(v) − b·v`` to one side's positions and mean tick forces."""
    dt = np.diff(t)
    dp = np.diff(p)
    v_mean = dp / dt
    rows: list[list[float]] = []
    rhs: list[float] = []
    start = 0
    while True:
        stop = int(np.searchsorted(t, t[start] + _WINDOW_S))
        if stop >= t.size:
            break
        ticks = slice(start, stop)
        tau = t[start : stop + 1] - t[start]
        start = stop
        v_seg = v_mean[ticks]
        if np.min(np.abs(v_seg)) < _MIN_FIT_SPEED_MPS or np.ptp(np.sign(v_seg)) > 0:
            continue  # Coulomb friction through zero speed is not sgn(v)
        psi = np.sin(np.pi * tau / tau[-1]) ** 2  # at the ticks; zero at both ends
        psi_bar = 0.5 * (psi[:-1] + psi[1:])  # mean over each tick (ψ linear between ticks)
        weight = psi_bar * dt[ticks]
        norm = float(np.sum(weight))
        rows.append(
            [
                float(np.sum(psi[1:-1] * np.diff(v_seg))) / norm,
                float(np.sign(v_seg[0])),
                float(np.sum(psi_bar * dp[ticks])) / norm,
            ]
        )
        rhs.append(float(np.sum(weight * force[ticks])) / norm)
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
