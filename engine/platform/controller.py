"""The platform in the loop: set-points from the chair's motion, the deck's measured
attitude, homing and the encoders' re-zeroing.

Each running tick (:meth:`PlatformController.update`): terrain under the chair
(:mod:`~engine.platform.targets`) → motion cueing (:mod:`~engine.platform.cueing`) →
tilt tracker (:mod:`~engine.platform.tracker`) → exact inverse kinematics
(:mod:`~engine.platform.kinematics`) → set-points kept inside the usable stroke and the
actuators' speed limit. Every tick, whatever the state (:meth:`measure`): the deck's
attitude by forward kinematics of the measured extensions — what the telemetry shows and
what the supervisor's tilt checks use.

Two frames: the rig's encoders, and the engine's, which is the rig's minus the offsets
found by homing. :meth:`correct` turns a reading into the engine's frame; :meth:`to_rig`
turns set-points back. Everything downstream (supervisor, tracker, kinematics) works in
the engine's frame. Real-time safe after construction: the LQR is designed in
``__init__`` (python-control), never in a tick.
"""

from __future__ import annotations

import math
from enum import StrEnum
from operator import add, sub
from typing import Protocol

from drivers.base import RigCommand, RigDriver, RigSensors, motor_command
from engine.chair import TerrainSampler
from engine.platform.config import PlatformConfig
from engine.platform.cueing import MotionCueing
from engine.platform.forward_solver import ForwardSolver
from engine.platform.homing import HomingRoutine, HomingStatus
from engine.platform.kinematics import KinematicsError, PlatformKinematics
from engine.platform.targets import TerrainTargets
from engine.platform.tracker import TiltTracker, make_tracker

_new_record = tuple.__new__


class ChairMotion(Protocol):
    """What the platform reads from the virtual chair (:class:`engine.chair.VirtualChair`)."""

    x_m: float
    y_m: float
    heading_rad: float
    speed_mps: float
    accel_mps2: float
    yaw_rate_radps: float
    sin_pitch: float
    """sin of the terrain pitch at the chair's pose, as the chair sampled it this tick."""
    sin_roll: float


class HomingOutcome(StrEnum):
    RUNNING = "running"
    REZERO = "rezero"
    """Every edge found: call :meth:`PlatformController.rezero` after this tick's write."""
    HOMED = "homed"
    """Re-zeroed: the supervisor may be told ``homed``."""
    FAILED = "failed"


class PlatformController:
    """One platform's real-time pipeline and its state (not thread-safe: the loop's)."""

    def __init__(self, config: PlatformConfig, dt_s: float) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be a positive number, got {dt_s!r}")
        self.config = config
        self.dt_s = dt_s
        self.n = config.actuator_count
        geometry = config.geometry
        self.kinematics = PlatformKinematics(geometry) if geometry is not None else None
        self._fk = ForwardSolver(self.kinematics) if self.kinematics is not None else None
        self.cueing = MotionCueing(config.cueing, dt_s)
        self.tracker: TiltTracker | None = (
            make_tracker(config.tracker, dt_s) if geometry is not None else None
        )
        self.targets: TerrainTargets | None = None
        act = config.actuator
        self._lo = act.min_setpoint_m
        self._hi = act.max_setpoint_m
        self._step = act.speed_limit_mps * dt_s
        self.offsets_m: tuple[float, ...] = (0.0,) * self.n
        """Rig encoder reading minus the engine's (true) extension [m], from homing."""
        self._offset = False
        self.pitch_rad = 0.0
        """Measured attitude [rad] (forward kinematics of this tick's extensions)."""
        self.roll_rad = 0.0
        self.measure_failures = 0
        self.setpoints_m: tuple[float, ...] = ()
        """Last set-points proposed while running [m, engine frame]."""
        self.homing: HomingRoutine | None = None
        self._rezeroed = False
        self._homing_tilt_cap = -1.0
        """Largest tilt [rad] homing may reach: the cueing limit, or where it started."""
        self.warning = ""
        """A warning not yet reported (the loop moves it into the session's events)."""
        self._warned = False

    # -- frames -----------------------------------------------------------------------------

    def correct(self, sensors: RigSensors) -> RigSensors:
        """The reading in the engine's frame (the same record when nothing is corrected)."""
        if not self._offset:
            return sensors
        pos = sensors[7]
        if len(pos) != self.n:
            return sensors  # the supervisor faults a wrong count; nothing to correct
        fixed = tuple(map(sub, pos, self.offsets_m))
        out: RigSensors = _new_record(RigSensors, (*sensors[:7], fixed, *sensors[8:]))
        return out

    def to_rig(self, setpoints_m: tuple[float, ...]) -> tuple[float, ...]:
        """Set-points in the rig's encoder frame (``()`` stays ``()``: hold)."""
        if not self._offset or len(setpoints_m) != self.n:
            return setpoints_m
        return tuple(map(add, setpoints_m, self.offsets_m))

    def to_rig_command(self, command: RigCommand) -> RigCommand:
        """A command with its set-points in the rig's frame (the same record if unchanged)."""
        if not self._offset or len(command[2]) != self.n:
            return command
        return motor_command(command[0], command[1], tuple(map(add, command[2], self.offsets_m)))

    # -- measurement ------------------------------------------------------------------------

    def measure(self, positions_m: tuple[float, ...]) -> tuple[float, float]:
        """The deck's attitude (pitch, roll) [rad] from its extensions [m, engine frame].

        (0, 0) for a deck the engine does not know; NaN when no attitude gives these
        extensions (a broken sensor: the supervisor's non-finite check faults on it).
        """
        fk = self._fk
        if fk is None:
            return 0.0, 0.0
        if len(positions_m) != self.n:
            self.measure_failures += 1
            return math.nan, math.nan
        att = fk.solve(positions_m)
        if att is None:
            self.measure_failures += 1
            return math.nan, math.nan
        self.pitch_rad, self.roll_rad = att
        return att

    # -- a session --------------------------------------------------------------------------

    def begin_session(self, terrain: TerrainSampler, targets: TerrainTargets | None = None) -> None:
        """A new session on ``terrain``: its targets (``targets``, built off the tick by
        the live loop's design job, or built here), and its first warning still to come."""
        self.targets = (
            targets if targets is not None else TerrainTargets(terrain, self.config.targets)
        )
        self._warned = False
        self.warning = ""

    def reset(self, positions_m: tuple[float, ...]) -> None:
        """(Re-)enter running from where the deck is: the targets start at the measured
        attitude and move off it at the cueing's bounded rate; no integral carried over."""
        pitch, roll = self.measure(positions_m)
        if not (math.isfinite(pitch) and math.isfinite(roll)):
            pitch = roll = 0.0
        self.cueing.reset(pitch, roll)
        if self.tracker is not None:
            self.tracker.reset(pitch, roll)
        self.setpoints_m = tuple(positions_m) if len(positions_m) == self.n else ()

    def update(self, chair: ChairMotion) -> tuple[float, ...]:
        """Set-points [m, engine frame] for this running tick; call :meth:`measure` first.

        ``()`` (hold) for a deck the engine does not know or before :meth:`begin_session`.
        """
        targets, tracker, kin = self.targets, self.tracker, self.kinematics
        if targets is None or tracker is None or kin is None:
            return ()
        speed = chair.speed_mps
        if targets.samples_ahead:
            targets.update(chair.x_m, chair.y_m, chair.heading_rad, speed)
        else:
            targets.from_chair(chair.sin_pitch, chair.sin_roll)
        cue = self.cueing
        cue.update(
            targets.pitch_rad, targets.roll_rad, chair.accel_mps2, speed, chair.yaw_rate_radps
        )
        if cue.terrain_clipped and not self._warned:
            self._warned = True
            limit = math.degrees(cue.params.tilt_limit_rad)
            pitch_deg = round(math.degrees(targets.pitch_rad), 1) + 0.0  # no "-0.0"
            roll_deg = round(math.degrees(targets.roll_rad), 1) + 0.0
            self.warning = (
                f"scenario steeper than the platform: terrain pitch {pitch_deg:.1f}°, roll "
                f"{roll_deg:.1f}° at ({chair.x_m:.1f}, {chair.y_m:.1f}) m is beyond ±{limit:g}°; "
                f"the platform's targets are clipped to ±{limit:g}°"
            )
        pitch, roll = self.pitch_rad, self.roll_rad
        if not (math.isfinite(pitch) and math.isfinite(roll)):
            return self.setpoints_m  # no trusted measurement: hold the last set-points
        cp, cr = tracker.update(
            cue.pitch_rad, cue.pitch_rate_radps, cue.roll_rad, cue.roll_rate_radps, pitch, roll
        )
        try:
            ext = kin.inverse(cp, cr)
        except KinematicsError:
            return self.setpoints_m
        prev = self.setpoints_m
        if len(prev) != self.n:
            prev = ext
        lo, hi, step = self._lo, self._hi, self._step
        out = []
        for i, e in enumerate(ext):
            p = prev[i]
            if e > p + step:
                e = p + step
            elif e < p - step:
                e = p - step
            out.append(lo if e < lo else (hi if e > hi else e))
        setpoints = self.setpoints_m = tuple(out)
        return setpoints

    def take_warning(self) -> str:
        text, self.warning = self.warning, ""
        return text

    # -- homing ------------------------------------------------------------------------------

    def start_homing(self) -> None:
        """A fresh homing run (each arm); the next :meth:`homing_update` starts it."""
        self.homing = HomingRoutine(
            self.config.homing, self.config.resolved_zero_marks_m, self._lo, self._hi
        )
        self._rezeroed = False
        self._homing_tilt_cap = -1.0

    def homing_update(self, t_s: float, sensors: RigSensors) -> tuple[float, ...]:
        """Set-points [m, engine frame] for this homing tick (``sensors`` corrected)."""
        homing = self.homing
        if homing is None:
            return ()
        if self.kinematics is not None and homing.status is HomingStatus.RUNNING:
            # A zero sensor that never covers would let its actuator run the deck out of
            # the tilt workspace: stop it at the cueing's limit, before the safety layer's
            # (or, for a deck that started beyond it, once it tilts further than it was).
            pitch, roll = self.pitch_rad, self.roll_rad
            tilt = max(abs(pitch), abs(roll))
            if self._homing_tilt_cap < 0.0:
                self._homing_tilt_cap = max(self.config.cueing.tilt_limit_rad, tilt + 1e-3)
            if not tilt <= self._homing_tilt_cap:
                homing.abort(
                    f"the deck reached pitch {math.degrees(pitch):.1f}°, roll "
                    f"{math.degrees(roll):.1f}° before every zero sensor was found",
                    sensors.actuator_positions_m,
                )
        setpoints = homing.update(t_s, sensors)
        if self._rezeroed:
            return tuple(s - c for s, c in zip(setpoints, homing.corrections_m, strict=True))
        return setpoints

    def homing_outcome(self) -> HomingOutcome:
        homing = self.homing
        if homing is None or homing.status is HomingStatus.RUNNING:
            return HomingOutcome.RUNNING
        if homing.status is HomingStatus.FAILED:
            return HomingOutcome.FAILED
        return HomingOutcome.HOMED if self._rezeroed else HomingOutcome.REZERO

    @property
    def homing_reason(self) -> str:
        return self.homing.reason if self.homing is not None else ""

    def rezero(self) -> None:
        """Apply the homing's corrections to the encoder offsets (between two ticks)."""
        homing = self.homing
        if homing is None or homing.status is not HomingStatus.DONE or self._rezeroed:
            return
        self.offsets_m = tuple(
            o + c for o, c in zip(self.offsets_m, homing.corrections_m, strict=True)
        )
        self._offset = any(o != 0.0 for o in self.offsets_m)
        self._rezeroed = True


def home_platform(
    driver: RigDriver, platform: PlatformController, t0_s: float = 0.0
) -> tuple[float, HomingOutcome]:
    """Home on a driver outside the live loop (headless runs, tests): read → homing →
    write each tick from ``t0_s`` until homed or failed; returns (time reached [s], outcome).

    There is no supervisor here: the caller checks the outcome (and the reason on failure).
    """
    dt = platform.dt_s
    platform.start_homing()
    limit_s = platform.config.homing.timeout_s + 1.0
    k = 0
    t = t0_s
    outcome = HomingOutcome.RUNNING
    while outcome is not HomingOutcome.HOMED and outcome is not HomingOutcome.FAILED:
        k += 1
        t = t0_s + k * dt
        sensors = platform.correct(driver.read(t))
        platform.measure(sensors.actuator_positions_m)
        setpoints = platform.homing_update(t, sensors)
        driver.write(motor_command(0.0, 0.0, platform.to_rig(setpoints)))
        outcome = platform.homing_outcome()
        if outcome is HomingOutcome.REZERO:
            platform.rezero()
            outcome = platform.homing_outcome()
        if t - t0_s > limit_s:
            break
    return t, outcome
