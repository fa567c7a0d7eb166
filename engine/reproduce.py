"""Reproduction of the seed paper's roller speed tests (its Figures 16–20): PID against LQR.

This module owns the paper's step and ramp (push) tests on a free wheel (nobody pushing):
the set-point profiles, the per-tick loop that runs them on a rig driver in simulated time,
the response metrics with their definitions, and the figures. The rig is first calibrated
(:func:`engine.calibration.run_calibration`) and every controller is designed on the
*identified* rim mass of its side, as a session would; the feedforward is the identified
friction at the set-point speed plus m̂·a of the set-point. The speed fed back is the
:class:`engine.observer.RimForceObserver` estimate from the encoder, as in the live loop.
Each tick is ``read(t) → observer → controller → write``. The driver comes from a factory
(``engine`` never imports a concrete driver); both sides run, a metrics row is the worse
side, the figures show the left. Only :func:`write_figures` writes files (matplotlib, Agg).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from drivers.base import RigCommand, RigDriver
from engine.calibration import CalibrationResult, run_calibration
from engine.control_design import design_force_observer, design_speed_lqr, design_speed_pid
from engine.observer import RimForceObserver, RimModel
from engine.params import SimParams, params_to_dict
from engine.speed_control import LqrSpeedController, PidSpeedController

FloatArray = npt.NDArray[np.float64]
Controller = Literal["pid", "lqr"]
CONTROLLERS: tuple[Controller, ...] = ("pid", "lqr")
SETTLING_BAND = 0.02
"""Settling band as a fraction of the set-point change (2 %)."""
STEADY_STATE_FRACTION = 0.2
"""Steady-state error: mean over this last fraction of the hold."""
METRIC_SMOOTHING_S = 0.005
"""Centred moving average applied to the measured speed before :func:`metrics_row`: at 1 kHz
the observer's estimate has σ ≈ 2.5 mm/s with peaks near 9 mm/s, too close to the 10 mm/s
band of a 2 % settling criterion at 0.5 m/s; 5 ms brings the peaks to ~3 mm/s."""


# ------------------------------------------------------------------------ metrics
def _crossing_s(t: FloatArray, y: FloatArray, level: float) -> float:
    """First time ``y`` reaches ``level`` from below, linearly interpolated (inf if never)."""
    above = np.flatnonzero(y >= level)
    if above.size == 0:
        return math.inf
    i = int(above[0])
    if i == 0:
        return float(t[0])
    frac = (level - y[i - 1]) / (y[i] - y[i - 1])
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def rise_time_s(t_s: FloatArray, y: FloatArray, initial: float, final: float) -> float:
    """10–90 % rise time: first reaching initial + 0.9Δ minus first reaching initial + 0.1Δ,
    Δ = final − initial (falling responses mirrored); inf if 90 % is never reached."""
    sign = 1.0 if final >= initial else -1.0
    z = sign * (y - initial)
    delta = sign * (final - initial)
    return _crossing_s(t_s, z, 0.9 * delta) - _crossing_s(t_s, z, 0.1 * delta)


def overshoot_pct(y: FloatArray, initial: float, final: float) -> float:
    """Peak excursion beyond ``final`` as a percentage of |final − initial| (0 if none)."""
    sign = 1.0 if final >= initial else -1.0
    peak = float(np.max(sign * (y - final)))
    return 100.0 * max(0.0, peak) / abs(final - initial)


def settling_time_s(
    t_s: FloatArray, y: FloatArray, initial: float, final: float, start_s: float
) -> float:
    """Time after ``start_s`` after which |y − final| stays within 2 % of |final − initial|,
    the last exit from the band interpolated; inf if the last sample is still outside."""
    err = np.abs(y - final) - SETTLING_BAND * abs(final - initial)
    outside = np.flatnonzero(err > 0.0)
    if outside.size == 0:
        return 0.0
    i = int(outside[-1])
    if i == err.size - 1:
        return math.inf
    frac = err[i] / (err[i] - err[i + 1])
    return max(0.0, float(t_s[i] + frac * (t_s[i + 1] - t_s[i])) - start_s)


def steady_state_error_mps(
    t_s: FloatArray, setpoint: FloatArray, y: FloatArray, hold: tuple[float, float]
) -> float:
    """Mean of set-point − y over the last 20 % of the hold window ``(start, end)`` [s]."""
    start, end = hold
    sel = (t_s >= end - STEADY_STATE_FRACTION * (end - start)) & (t_s <= end)
    return float(np.mean(setpoint[sel] - y[sel]))


def rms(x: FloatArray) -> float:
    """Root mean square of a sampled signal."""
    return float(np.sqrt(np.mean(np.square(x))))


def centred_average(y: FloatArray, samples: int) -> FloatArray:
    """Centred moving average over ``samples`` (made odd), the ends padded with their value."""
    half = max(0, samples // 2)
    if half == 0:
        return y.copy()
    kernel = np.full(2 * half + 1, 1.0 / (2 * half + 1))
    return np.convolve(np.pad(y, half, mode="edge"), kernel, mode="valid")


# ------------------------------------------------------------------------ the tests
@dataclass(frozen=True)
class ReproductionConfig:
    """Set-point shapes and durations [s, m/s, m/s²] of the paper's tests."""

    speeds_mps: tuple[float, ...] = (0.5, 0.7, 1.0)
    lead_s: float = 0.2
    """At rest before the set-point changes."""
    step_hold_s: float = 2.0
    ramp_rise_s: float = 0.5
    """The push: the set-point rises linearly from 0 to the test speed."""
    ramp_hold_s: float = 1.0
    coast_s: float = 1.5
    """After the hold the ramp's set-point coasts down at ``coast_decel_mps2`` (floored at 0)."""
    coast_decel_mps2: float = 0.3

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            values = value if isinstance(value, tuple) else (value,)
            if not values or not all(math.isfinite(v) and v > 0.0 for v in values):
                raise ValueError(f"reproduce.{name} must be positive and finite, got {value!r}")


@dataclass(frozen=True)
class ResponseTest:
    """A step or a ramp to ``speed_mps``, starting at ``change_s`` and reaching it at
    ``reached_s``, held until ``hold_end_s`` [s]; the metrics use [change_s, hold_end_s]."""

    name: str
    kind: Literal["step", "ramp"]
    speed_mps: float
    change_s: float
    reached_s: float
    hold_end_s: float
    duration_s: float
    coast_decel_mps2: float = 0.0
    """Deceleration of a ramp's set-point after the hold (floored at 0 m/s)."""

    def setpoint(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(speed [m/s], acceleration [m/s²]) of the set-point at the times ``t_s``."""
        v, decel_mps2 = self.speed_mps, self.coast_decel_mps2
        if self.kind == "step":
            speed = np.where(t_s >= self.change_s, v, 0.0)
            return speed, np.zeros_like(t_s)
        rise = self.reached_s - self.change_s
        up = np.clip((t_s - self.change_s) / rise, 0.0, 1.0) * v
        down = np.maximum(0.0, v - decel_mps2 * np.maximum(0.0, t_s - self.hold_end_s))
        speed = np.where(t_s <= self.hold_end_s, up, down)
        rising = (t_s >= self.change_s) & (t_s < self.reached_s)
        falling = (t_s > self.hold_end_s) & (down > 0.0)
        return speed, np.where(rising, v / rise, np.where(falling, -decel_mps2, 0.0))


def paper_tests(cfg: ReproductionConfig) -> tuple[ResponseTest, ...]:
    """step_<v> and ramp_<v> for each test speed, as in the paper's Figures 16–19."""
    c, hold = cfg.lead_s, cfg.lead_s + cfg.step_hold_s
    reached, end = c + cfg.ramp_rise_s, c + cfg.ramp_rise_s + cfg.ramp_hold_s
    steps = [ResponseTest(f"step_{v:.1f}", "step", v, c, c, hold, hold) for v in cfg.speeds_mps]
    ramps = [
        ResponseTest(
            f"ramp_{v:.1f}", "ramp", v, c, reached, end, end + cfg.coast_s, cfg.coast_decel_mps2
        )
        for v in cfg.speeds_mps
    ]
    return (*steps, *ramps)


@dataclass(frozen=True)
class ResponseTrace:
    """Time series of one test with one controller; speeds are the observer's estimates."""

    controller: Controller
    test: ResponseTest
    time_s: FloatArray
    setpoint_mps: FloatArray
    speed_mps: tuple[FloatArray, FloatArray]
    """(left, right) measured speed [m/s]."""
    roller_torque_nm: tuple[FloatArray, FloatArray]
    """(left, right) roller torque = reported motor torque × N [N·m]."""


@dataclass(frozen=True)
class MetricsRow:
    """Response metrics of one test (worse of the two sides; see the module docstring)."""

    controller: Controller
    test: str
    rise_time_s: float
    overshoot_pct: float
    settling_time_s: float
    steady_state_error_mps: float
    tracking_rms_mps: float
    """RMS of set-point − speed over the whole test."""
    roller_torque_rms_nm: float


@dataclass(frozen=True)
class Reproduction:
    """All rows and traces, with what produced them."""

    rows: tuple[MetricsRow, ...]
    traces: tuple[ResponseTrace, ...]
    calibration: CalibrationResult
    parameters: dict[str, Any]
    """Everything in effect: SimParams, test shapes, calibration, controller gains."""


def metrics_row(trace: ResponseTrace) -> MetricsRow:
    """Metrics of ``trace`` on its speed smoothed over :data:`METRIC_SMOOTHING_S`.

    Step metrics of a ramp are taken against its plateau, from the start of the push.
    """
    test, t, sp = trace.test, trace.time_s, trace.setpoint_mps
    hold = t <= test.hold_end_s
    window = round(METRIC_SMOOTHING_S / float(t[1] - t[0]))
    speeds = [centred_average(y, window) for y in trace.speed_mps]
    per_side = [
        (
            rise_time_s(t[hold], y[hold], 0.0, test.speed_mps),
            overshoot_pct(y[hold], 0.0, test.speed_mps),
            settling_time_s(t[hold], y[hold], 0.0, test.speed_mps, test.change_s),
            steady_state_error_mps(t, sp, y, (test.reached_s, test.hold_end_s)),
            rms(sp - y),
            rms(tq),
        )
        for y, tq in zip(speeds, trace.roller_torque_nm, strict=True)
    ]
    worst = (max(side, key=abs) for side in zip(*per_side, strict=True))
    return MetricsRow(trace.controller, test.name, *worst)


# ------------------------------------------------------------------------ the loop
def _controller(
    kind: Controller, mass_kg: float, params: SimParams
) -> PidSpeedController | LqrSpeedController:
    """The controller designed at the rig's lag, the loop period and the speed bandwidth."""
    ctl, lag = params.control, params.rig.motor_lag_s
    if kind == "pid":
        pid = design_speed_pid(mass_kg, lag, ctl.period_s, ctl.speed_bandwidth_hz)
        return PidSpeedController(pid, ctl.period_s)
    lqr = design_speed_lqr(mass_kg, lag, ctl.period_s, ctl.speed_bandwidth_hz)
    return LqrSpeedController(lqr, ctl.period_s, lag)


def run_test(
    driver: RigDriver,
    test: ResponseTest,
    kind: Controller,
    rims: tuple[RimModel, RimModel],
    params: SimParams,
) -> ResponseTrace:
    """Run ``test`` on a rig at rest with controllers designed on the calibrated ``rims``."""
    rig, dt = params.rig, params.control.period_s
    n = math.floor(test.duration_s / dt + 1e-9) + 1
    t = np.asarray(np.arange(n) * dt, dtype=np.float64)
    sp, acc = test.setpoint(t)
    fpt, limit = rig.rim_force_per_motor_torque_per_m, rig.rim_force_limit_n
    step_m, ratio = rig.encoder_step_m, rig.motor_to_roller_ratio
    # Mean share over one period of the motor lag's remaining deviation (τ/dt)(1 − e^{−dt/τ}).
    lag = rig.motor_lag_s
    lag_avg = lag / dt * (1.0 - math.exp(-dt / lag)) if lag > 0.0 else 0.0
    ctrls = [_controller(kind, rim.mass_kg, params) for rim in rims]
    bw_hz = params.control.observer_bandwidth_hz
    obs = [RimForceObserver(m, design_force_observer(m.mass_kg, dt, bw_hz), dt) for m in rims]
    speed, torque = np.zeros((2, n)), np.zeros((2, n))
    cmd_n = [0.0, 0.0]  # rim force commanded last tick [N]
    start_n = [0.0, 0.0]  # motor rim force reported last tick, where the lag started [N]
    for k in range(n):
        sensors = driver.read(float(t[k]))
        counts = (sensors.encoder_left_counts, sensors.encoder_right_counts)
        reported = (sensors.motor_left_torque_nm, sensors.motor_right_torque_nm)
        for s in (0, 1):
            if k == 0:
                obs[s].reset(counts[s] * step_m)
            # The force that acted over the last period: the command through the lag.
            obs[s].update(counts[s] * step_m, cmd_n[s] + (start_n[s] - cmd_n[s]) * lag_avg)
            v = obs[s].speed_mps
            ff = rims[s].mass_kg * acc[k] + rims[s].friction_n(sp[k])
            cmd_n[s] = ctrls[s].update(sp[k] - v, ff, limit)
            start_n[s] = reported[s] * fpt
            speed[s, k] = v
            torque[s, k] = reported[s] * ratio
        driver.write(RigCommand(cmd_n[0] / fpt, cmd_n[1] / fpt))
    driver.safe_stop()
    return ResponseTrace(kind, test, t, sp, (speed[0], speed[1]), (torque[0], torque[1]))


def run_reproduction(
    params: SimParams,
    make_driver: Callable[[], RigDriver],
    cfg: ReproductionConfig | None = None,
    progress: Callable[[float], None] | None = None,
) -> Reproduction:
    """Calibrate a rig from ``make_driver``, then run every test with PID and LQR.

    Each test gets a fresh driver (a rig at rest; the sim's seeded truth is the same).
    """
    cfg = ReproductionConfig() if cfg is None else cfg
    rate = params.control.rate_hz
    cal = run_calibration(make_driver(), params.rig, params.chair.wheel_radius_m, rate_hz=rate)
    rims = cal.rim_models()
    tests = paper_tests(cfg)
    runs = [(kind, test) for kind in CONTROLLERS for test in tests]
    traces: list[ResponseTrace] = []
    for i, (kind, test) in enumerate(runs):
        traces.append(run_test(make_driver(), test, kind, rims, params))
        if progress is not None:
            progress((i + 1) / len(runs))
    gains = {
        f"{kind}_{side}": _controller(kind, rim.mass_kg, params).gains.to_dict()
        for kind in CONTROLLERS
        for side, rim in zip(("left", "right"), rims, strict=True)
    }
    parameters = {
        **params_to_dict(params),
        "reproduce": asdict(cfg),
        "speed_estimate": "engine.observer.RimForceObserver",
        "calibration": cal.to_dict(),
        "controller_gains": gains,
    }
    rows = tuple(metrics_row(tr) for tr in traces)
    return Reproduction(rows, tuple(traces), cal, parameters)


# ------------------------------------------------------------------------ figures
def write_figures(result: Reproduction, out_dir: Path) -> list[Path]:
    """Write step_responses.png, ramp_responses.png and roller_torque.png into ``out_dir``.

    Like the paper's Figures 16/18 (steps), 17/19 (ramps) and 20 (roller torque, PID
    against LQR during the pushes); the left roller is shown.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out_dir.mkdir(parents=True, exist_ok=True)
    by_key = {(tr.controller, tr.test.name): tr for tr in result.traces}
    tests = {tr.test.name: tr.test for tr in result.traces}
    names = {k: [n for n, test in tests.items() if test.kind == k] for k in ("step", "ramp")}
    files: list[Path] = []

    def save(fig: Figure, name: str) -> None:
        FigureCanvasAgg(fig)
        fig.savefig(out_dir / name, dpi=110)
        files.append(out_dir / name)

    for kind, title in (("step", "speed step response"), ("ramp", "speed ramp (push) response")):
        zoom = kind == "step"  # a second column zoomed on the 0.2 s after the step
        fig = Figure(figsize=(12.0 if zoom else 9.0, 6.5), layout="constrained")
        grid = fig.subplots(2, 2 if zoom else 1, sharex="col", squeeze=False)
        for row, ctl in zip(grid, CONTROLLERS, strict=True):
            for ax in row:
                for j, name in enumerate(names[kind]):
                    tr = by_key[(ctl, name)]
                    ax.plot(tr.time_s, tr.setpoint_mps, "--", color=f"C{j}", lw=1.0)
                    ax.plot(tr.time_s, tr.speed_mps[0], color=f"C{j}", lw=1.2, label=name)
                ax.set_ylabel("roller speed [m/s]")
                ax.grid(True, alpha=0.3)
            row[0].set_title(f"{ctl.upper()} {title} (MV solid, SP dashed)")
            row[0].legend(fontsize=8, loc="lower right")
            if zoom:
                change = by_key[(ctl, names[kind][0])].test.change_s
                row[1].set_xlim(change - 0.02, change + 0.2)
                row[1].set_title(f"{ctl.upper()}: first 0.2 s after the step")
        for ax in grid[-1]:
            ax.set_xlabel("time [s]")
        save(fig, f"{kind}_responses.png")

    fig = Figure(figsize=(9.0, 7.5), layout="constrained")
    axes = fig.subplots(len(names["ramp"]), 1, sharex=True, squeeze=False)[:, 0]
    for ax, name in zip(axes, names["ramp"], strict=True):
        for j, ctl in enumerate(CONTROLLERS):
            t, tq = by_key[(ctl, name)].time_s, by_key[(ctl, name)].roller_torque_nm[0]
            avg = centred_average(tq, round(0.02 / float(t[1] - t[0])))
            ax.plot(t, tq, color=f"C{j}", lw=0.5, alpha=0.3)
            label = f"{ctl.upper()} (rms {rms(tq):.3g})"
            ax.plot(t, avg, ("-", "--")[j], color=f"C{j}", lw=1.6, label=label)
        ax.set_title(f"Roller torque during {name} (faint: 1 kHz samples, bold: 20 ms average)")
        ax.set_ylabel("roller torque [N·m]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    save(fig, "roller_torque.png")
    return files
