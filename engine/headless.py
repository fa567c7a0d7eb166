"""Headless simulation: the loop body of the live engine, run as fast as the CPU allows.

``run_rendered`` drives a rig driver and the :class:`~engine.haptics.HapticRenderer` with
the same call order as the live loop (read → update → write), with a virtual rider as the
person in the chair. Every tick is recorded into typed arrays (8 bytes a value; a Python
list of floats would cost four times that). ``run_reference`` integrates the virtual chair
alone, finely, with the very same hand-rim torque series replayed — the ground truth that
the fidelity figures compare the rendered wheel speeds against (DESIGN §4). Given a
:class:`~engine.platform.PlatformController` (homed already), ``run_rendered`` also drives
the platform as the live loop does and records its targets and measured attitude
(:data:`PLATFORM_COLUMNS`).
"""

from __future__ import annotations

import gc
import math
import time
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from drivers.base import HandTorqueInput, RigDriver, motor_command
from engine.chair import ChairState, TerrainSampler, VirtualChair
from engine.haptics import HapticRenderer
from engine.params import ChairParams
from engine.platform.controller import PlatformController

Array = NDArray[np.float64]

COLUMNS: tuple[tuple[str, str], ...] = (
    ("t_s", "time"),
    ("x_m", "virtual chair x (east)"),
    ("y_m", "virtual chair y (north)"),
    ("heading_rad", "virtual chair heading, CCW from east"),
    ("pitch_rad", "slope under the chair along the heading, nose up positive"),
    ("roll_rad", "cross-slope under the chair, left side up positive"),
    ("wheel_left_mps", "rendered left rim speed (the rig's wheel, what the user feels)"),
    ("wheel_right_mps", "rendered right rim speed"),
    ("target_left_mps", "virtual left wheel speed the roller tracks"),
    ("target_right_mps", "virtual right wheel speed the roller tracks"),
    ("hand_left_nm", "left hand-rim torque applied by the rider"),
    ("hand_right_nm", "right hand-rim torque applied by the rider"),
    ("motor_left_nm", "left motor torque command"),
    ("motor_right_nm", "right motor torque command"),
    ("est_force_left_n", "estimated left hand-rim force (observer)"),
    ("est_force_right_n", "estimated right hand-rim force (observer)"),
)
PLATFORM_COLUMNS: tuple[tuple[str, str], ...] = (
    ("platform_pitch_rad", "deck pitch measured (forward kinematics of the extensions)"),
    ("platform_roll_rad", "deck roll measured"),
    ("platform_target_pitch_rad", "cueing's pitch target the tracker follows"),
    ("platform_target_roll_rad", "cueing's roll target"),
    ("platform_terrain_pitch_rad", "terrain pitch under the chair before cueing"),
    ("platform_terrain_roll_rad", "terrain roll under the chair before cueing"),
    ("platform_min_extension_m", "smallest actuator extension measured (engine frame)"),
    ("platform_max_extension_m", "largest actuator extension measured"),
    ("platform_limit_flags", "limit-switch bits the rig reports"),
)
"""Recorded as well when ``run_rendered`` drives a platform."""


class Rider(Protocol):
    def torque_nm(
        self,
        t_s: float,
        x_m: float,
        y_m: float,
        heading_rad: float,
        speed_left_mps: float,
        speed_right_mps: float,
        pitch_sin: float,
    ) -> tuple[float, float]: ...


class SimulatedRig(RigDriver, HandTorqueInput, Protocol):
    """A rig whose wheels a simulated human can push, and whose true speeds can be read."""

    @property
    def wheel_speed_mps(self) -> tuple[float, float]: ...


@dataclass
class Recording:
    """Per-tick time series of a rendered run, column name → array."""

    columns: dict[str, Array] = field(default_factory=dict)
    ticks: int = 0
    wall_s: float = 0.0

    def __getitem__(self, name: str) -> Array:
        return self.columns[name]


def run_rendered(
    renderer: HapticRenderer,
    driver: SimulatedRig,
    rider: Rider,
    start: ChairState,
    duration_s: float,
    progress: Callable[[float], None] | None = None,
    platform: PlatformController | None = None,
    start_t_s: float = 0.0,
) -> Recording:
    """Run the rendered loop for ``duration_s`` of simulated time at the renderer's rate.

    ``platform``: drive the platform too (homed already, on this driver); ``start_t_s``:
    the driver's clock at the first tick (after a headless homing, say).
    """
    dt = renderer.dt_s
    n = round(duration_s / dt)
    # Typed arrays, one extend per tick (16 appends cost three times as much), in chunks
    # of 4096 ticks so a long session never reallocates (and page-faults) one huge array;
    # pitch and roll are stored as sines and converted once at the end.
    chunks: list[array[float]] = []
    flat = array("d")
    extend = flat.extend
    chair = renderer.chair
    sensors = driver.read(start_t_s)
    renderer.reset(start, sensors)
    width = len(COLUMNS)
    if platform is not None:
        sensors = platform.correct(sensors)
        platform.reset(sensors.actuator_positions_m)
        width += len(PLATFORM_COLUMNS)
        cue = platform.cueing
    read = driver.read
    write = driver.write
    update = renderer.update
    push = driver.apply_hand_torque_nm
    torque = rider.torque_nm
    obs_l = renderer.obs_left
    obs_r = renderer.obs_right
    every = max(1, n // 100)
    # As in the live loop, no cyclic garbage collection during the ticks: they create only
    # short-lived tuples (freed by reference counting), while a collection would walk the
    # terrain raster's hundred thousand node tuples again and again.
    gc_enabled = gc.isenabled()
    gc.disable()
    try:
        wall0 = time.perf_counter()
        for k in range(n):
            t = start_t_s + k * dt
            sensors = read(t)
            if platform is not None:
                sensors = platform.correct(sensors)
                pos = sensors.actuator_positions_m
                pitch, roll = platform.measure(pos)
                command = update(sensors, t - sensors.t_s)
                setpoints = platform.to_rig(platform.update(chair))
                command = motor_command(command[0], command[1], setpoints)
                targets = platform.targets
                extend(
                    (
                        pitch,
                        roll,
                        cue.pitch_rad,
                        cue.roll_rad,
                        targets.pitch_rad if targets is not None else 0.0,
                        targets.roll_rad if targets is not None else 0.0,
                        min(pos),
                        max(pos),
                        float(sensors.limit_flags),
                    )
                )
            else:
                command = update(sensors, t - sensors.t_s)
            write(command)
            speed_l, speed_r = driver.wheel_speed_mps
            tau_l, tau_r = torque(
                t, chair.x_m, chair.y_m, chair.heading_rad, speed_l, speed_r, chair.sin_pitch
            )
            push(tau_l, tau_r)
            extend(
                (
                    t,
                    chair.x_m,
                    chair.y_m,
                    chair.heading_rad,
                    chair.sin_pitch,
                    chair.sin_roll,
                    speed_l,
                    speed_r,
                    renderer.target_left_mps,
                    renderer.target_right_mps,
                    tau_l,
                    tau_r,
                    command[0],
                    command[1],
                    obs_l.hand_force_n,
                    obs_r.hand_force_n,
                )
            )
            if not (k + 1) & 4095:
                chunks.append(flat)
                flat = array("d")
                extend = flat.extend
            if progress is not None and k % every == 0:
                progress(k / n)
        wall = time.perf_counter() - wall0
    finally:
        if gc_enabled:
            gc.enable()

    driver.safe_stop()
    chunks.append(flat)
    table = np.concatenate([np.frombuffer(c, dtype=np.float64) for c in chunks]).reshape(n, width)
    names = COLUMNS if platform is None else PLATFORM_COLUMNS + COLUMNS
    columns = {name: np.ascontiguousarray(table[:, i]) for i, (name, _) in enumerate(names)}
    columns["pitch_rad"] = np.arcsin(columns["pitch_rad"])
    columns["roll_rad"] = np.arcsin(columns["roll_rad"])
    rec = Recording(columns)
    rec.ticks = n
    rec.wall_s = wall
    return rec


@dataclass(frozen=True)
class Reference:
    """Ground truth: the virtual chair alone under the recorded hand-rim torques."""

    t_s: Array
    x_m: Array
    y_m: Array
    wheel_left_mps: Array
    wheel_right_mps: Array
    wall_s: float


def run_reference(
    chair_params: ChairParams,
    terrain: TerrainSampler,
    start: ChairState,
    t_s: Array,
    hand_left_nm: Array,
    hand_right_nm: Array,
    substeps: int = 10,
) -> Reference:
    """Integrate the chair alone at ``substeps`` × the loop rate with the torques held
    over each period (as the rig held them), sampling at the loop's ticks."""
    chair = VirtualChair(chair_params, terrain)
    chair.reset(start)
    n = len(t_s)
    dt = float(t_s[1] - t_s[0]) if n > 1 else 1e-3
    h = dt / substeps
    inv_r = 1.0 / chair_params.wheel_radius_m
    xs = np.empty(n)
    ys = np.empty(n)
    wl = np.empty(n)
    wr = np.empty(n)
    tl = hand_left_nm.tolist()
    tr = hand_right_nm.tolist()
    half_b = 0.5 * chair_params.track_width_m
    step = chair.step
    wall0 = time.perf_counter()
    for k in range(n):
        # Same sampling as the rendered record: wheel speeds at t_k, pose after the step.
        half = half_b * chair.yaw_rate_radps
        wl[k] = chair.speed_mps - half
        wr[k] = chair.speed_mps + half
        f_l = tl[k] * inv_r
        f_r = tr[k] * inv_r
        for _ in range(substeps):
            step(h, f_l, f_r)
        xs[k] = chair.x_m
        ys[k] = chair.y_m
    return Reference(t_s, xs, ys, wl, wr, time.perf_counter() - wall0)


@dataclass(frozen=True)
class Fidelity:
    rms_speed_error_pct: float
    rms_speed_error_left_pct: float
    rms_speed_error_right_pct: float
    end_position_error_m: float
    max_position_error_m: float

    def to_dict(self) -> dict[str, float]:
        return {
            "rms_speed_error_pct": self.rms_speed_error_pct,
            "rms_speed_error_left_pct": self.rms_speed_error_left_pct,
            "rms_speed_error_right_pct": self.rms_speed_error_right_pct,
            "end_position_error_m": self.end_position_error_m,
            "max_position_error_m": self.max_position_error_m,
        }


def _rms_pct(rendered: Array, truth: Array) -> float:
    mean_abs = float(np.mean(np.abs(truth)))
    if mean_abs < 1e-6:
        return 0.0 if float(np.max(np.abs(rendered - truth))) < 1e-6 else math.inf
    return 100.0 * float(np.sqrt(np.mean((rendered - truth) ** 2))) / mean_abs


def fidelity(rec: Recording, ref: Reference) -> Fidelity:
    """RMS wheel-speed error over mean |truth| per wheel (worst reported) and position error."""
    left = _rms_pct(rec["wheel_left_mps"], ref.wheel_left_mps)
    right = _rms_pct(rec["wheel_right_mps"], ref.wheel_right_mps)
    dist = np.hypot(rec["x_m"] - ref.x_m, rec["y_m"] - ref.y_m)
    return Fidelity(
        max(left, right), left, right, float(dist[-1]) if len(dist) else 0.0, float(dist.max())
    )
