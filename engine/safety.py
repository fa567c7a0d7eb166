"""Per-tick safety checks: limits, sensor plausibility, heartbeats, deadline, oscillation.

:class:`SafetyMonitor` owns the little state the checks need (previous counts and seq,
window references, overrun and staleness counters, the oscillation detectors) and
answers, once per tick, with ``None`` or the first breach found as ``(code, detail)``.
It decides nothing about states or outputs: that is :mod:`engine.supervisor`'s job.

Real-time safe: ``check`` uses plain floats, allocates nothing on the healthy path (the
detail string is built only when a breach is found) and costs about 2 µs (see
docs/safety.md for the measurement). Its checks run in a fixed order, most urgent
first: e-stop input, driver fault, non-finite values, clock, driver heartbeat, deadline,
app heartbeat, limit switches, actuator travel, tilt, tilt rate, torque, speed, encoder
jump, then (only while the motors render a session) acceleration, frozen encoders and
oscillation.
"""

from __future__ import annotations

import math

from drivers.base import RigCommand, RigSensors
from engine.safety_limits import FaultCode, SafetyLimits

Violation = tuple[FaultCode, str]

_isfinite = math.isfinite
_ESTOP_INPUT: Violation = (FaultCode.ESTOP_INPUT, "e-stop input pressed")


class ReversalCounter:
    """Counts large reversals of a signal and flags ``n`` of them within ``window_s``.

    The signal is first low-passed at ``lowpass_alpha`` (the 100 Hz top of the band at
    1 kHz), which halves white sensor noise and passes a 20 Hz oscillation at 98 %. A
    reversal is the filtered signal coming back from its last extreme by more than
    ``band`` (hysteresis), so noise below the band never counts. ``n`` reversals inside the window
    mean an oscillation of at least (n − 1) / (2 window) Hz with a peak-to-peak swing above
    the band; a 1 Hz push makes two reversals a second and never reaches ``n`` ≥ 3 in 0.5 s.
    """

    __slots__ = ("_alpha", "_band", "_ext", "_i", "_n", "_rising", "_times", "_window", "_y")

    def __init__(self, band: float, n: int, window_s: float, lowpass_alpha: float = 1.0) -> None:
        if not 0.0 < lowpass_alpha <= 1.0:
            raise ValueError(f"lowpass_alpha must be in (0, 1], got {lowpass_alpha!r}")
        self._alpha = lowpass_alpha
        self._y = 0.0
        self._band = band
        self._n = n
        self._window = window_s
        self._times = [-math.inf] * n
        self._i = 0
        self._ext = 0.0
        self._rising = True

    def reset(self, value: float) -> None:
        """Forget the history; ``value`` is the signal's present value."""
        times = self._times
        for k in range(self._n):
            times[k] = -math.inf
        self._ext = value
        self._y = value
        self._rising = True

    def update(self, x: float, t_s: float) -> bool:
        """Feed one sample; True when the window now holds ``n`` reversals."""
        y = self._y
        x = y + self._alpha * (x - y)
        self._y = x
        ext = self._ext
        if self._rising:
            if x >= ext:
                self._ext = x
                return False
            if ext - x <= self._band:
                return False
            self._rising = False
        else:
            if x <= ext:
                self._ext = x
                return False
            if x - ext <= self._band:
                return False
            self._rising = True
        self._ext = x
        i = self._i
        self._times[i] = t_s
        i += 1
        if i == self._n:
            i = 0
        self._i = i
        # The slot after the newest holds the reversal n − 1 before it.
        return t_s - self._times[i] <= self._window


class SafetyMonitor:
    """The per-tick checks of DESIGN §6 over one rig with ``n_actuators`` actuators."""

    def __init__(
        self, limits: SafetyLimits, encoder_step_m: float, n_actuators: int, dt_s: float
    ) -> None:
        if not (_isfinite(encoder_step_m) and encoder_step_m > 0.0):
            raise ValueError(f"encoder_step_m must be a positive number, got {encoder_step_m!r}")
        self.limits = limits
        self.n_actuators = n_actuators
        lim = limits
        # Limits copied to plain attributes: one attribute lookup each in the hot path.
        self._torque_hard = lim.torque_hard_limit_nm
        self._speed = lim.speed_limit_mps
        self._accel = lim.accel_limit_mps2
        self._accel_window = lim.accel_window_s
        self._tilt = lim.tilt_limit_rad
        self._tilt_rate = lim.tilt_rate_limit_radps
        self._tilt_window = lim.tilt_rate_window_s
        self._pos_lo = -lim.actuator_margin_m
        self._pos_hi = lim.actuator_stroke_m + lim.actuator_margin_m
        self._jump_counts_per_s = lim.encoder_jump_mps / encoder_step_m
        self._stale_s = lim.encoder_stale_s
        self._stale_speed = lim.encoder_stale_speed_mps
        self._stale_drive_s = lim.encoder_stale_drive_s
        self._stale_torque = lim.encoder_stale_drive_torque_nm
        self._hb_ticks = lim.heartbeat_ticks
        # Counts unchanged this long at speed are a stuck encoder, not a stale link: more
        # stale ticks in a row than this already trip driver_heartbeat_lost.
        self._frozen_at_speed_s = lim.heartbeat_ticks * dt_s
        self._app_timeout = lim.app_heartbeat_timeout_s
        self._overrun_ticks = lim.overrun_ticks
        band_t, band_v = lim.instability_torque_band_nm, lim.instability_speed_band_mps
        n, w = lim.instability_reversals, lim.instability_window_s
        alpha = _lowpass_alpha(lim.instability_lowpass_hz, dt_s)
        self._osc = (
            ReversalCounter(band_t, n, w, alpha),
            ReversalCounter(band_t, n, w, alpha),
            ReversalCounter(band_v, n, w, alpha),
            ReversalCounter(band_v, n, w, alpha),
        )
        self.overruns = 0
        """Deadline overruns reported by the loop, in total."""
        self.overruns_in_row = 0
        self._primed = False
        self._prev_t = 0.0
        self._prev_sample_t = 0.0
        self._prev_seq = 0
        self._seq_stale = 0
        self._prev_cl = 0
        self._prev_cr = 0
        self._change_l_t = 0.0
        self._change_r_t = 0.0
        self._tilt_ref = (0.0, 0.0, 0.0)  # (t_s, pitch_rad, roll_rad)
        self._tilt_rebase = False
        self._motion_primed = False
        self._accel_ref = (0.0, 0.0, 0.0)  # (t_s, v_left_mps, v_right_mps)

    def reset_motion(self) -> None:
        """Forget the motion-only history; call when the motors start rendering again."""
        self._motion_primed = False

    def rebase_tilt(self) -> None:
        """The next tick's attitude starts a new tilt-rate window: its frame moved (the
        platform's encoders were re-zeroed by homing), not the platform."""
        self._tilt_rebase = True

    def check(
        self,
        t_s: float,
        sensors: RigSensors,
        proposed: RigCommand,
        speed_left_mps: float,
        speed_right_mps: float,
        pitch_rad: float,
        roll_rad: float,
        overrun: bool,
        app_heartbeat_age_s: float,
        motion_active: bool,
        watch_app: bool,
    ) -> Violation | None:
        """All checks for one tick; ``None`` or the first breach. Real-time safe.

        ``motion_active``: the motors render a session (acceleration, frozen-encoder and
        oscillation checks run). ``watch_app``: the session needs the app's heartbeat.
        """
        if sensors.estop_pressed:
            return _ESTOP_INPUT
        _t, cl, cr, tl, tr, _e, fault, pos, limit_flags, _z, seq = sensors
        if fault:
            code = FaultCode.LINK_LOST if fault == "link_lost" else FaultCode.DRIVER_FAULT
            return code, f"driver reports {fault!r}"
        pl, pr, sp = proposed
        total = (
            t_s + _t + tl + tr + pl + pr + speed_left_mps + speed_right_mps
            + pitch_rad + roll_rad + app_heartbeat_age_s + sum(pos) + sum(sp)
        )  # fmt: skip
        if not _isfinite(total):
            return FaultCode.NON_FINITE, _name_non_finite(
                t_s, sensors, proposed, speed_left_mps, speed_right_mps,
                pitch_rad, roll_rad, app_heartbeat_age_s,
            )  # fmt: skip

        # State updates first, so an early return below never leaves stale references.
        primed = self._primed
        dt = t_s - self._prev_t
        dcl = cl - self._prev_cl
        dcr = cr - self._prev_cr
        prev_seq = self._prev_seq
        # The jump limit scales with the time between the two *samples* (a serial reading
        # that arrives late after a stall legitimately carries several ticks of motion).
        sample_dt = _t - self._prev_sample_t
        self._prev_sample_t = _t
        self._prev_t = t_s
        self._prev_cl = cl
        self._prev_cr = cr
        self._prev_seq = seq
        if dcl:
            self._change_l_t = t_s
        if dcr:
            self._change_r_t = t_s
        tilt_rate_p = tilt_rate_r = 0.0
        if primed:
            if seq > prev_seq:
                self._seq_stale = 0
            else:
                self._seq_stale += 1
            t_ref, p_ref, r_ref = self._tilt_ref
            span = t_s - t_ref
            if self._tilt_rebase:
                self._tilt_rebase = False
                self._tilt_ref = (t_s, pitch_rad, roll_rad)
            elif span >= self._tilt_window:
                tilt_rate_p = (pitch_rad - p_ref) / span
                tilt_rate_r = (roll_rad - r_ref) / span
                self._tilt_ref = (t_s, pitch_rad, roll_rad)
        else:
            self._primed = True
            self._change_l_t = self._change_r_t = t_s
            self._tilt_ref = (t_s, pitch_rad, roll_rad)
        if overrun:
            self.overruns += 1
            self.overruns_in_row += 1
        else:
            self.overruns_in_row = 0

        if primed:
            if dt <= 0.0:
                return FaultCode.DEADLINE_OVERRUN, (
                    f"tick time did not advance ({t_s:.6f} s after {t_s - dt:.6f} s)"
                )
            if seq < prev_seq:
                return FaultCode.DRIVER_HEARTBEAT_LOST, f"seq went back from {prev_seq} to {seq}"
            if self._seq_stale >= self._hb_ticks:
                return FaultCode.DRIVER_HEARTBEAT_LOST, (
                    f"seq {seq} unchanged for {self._seq_stale} ticks"
                )
        if self.overruns_in_row >= self._overrun_ticks:
            return FaultCode.DEADLINE_OVERRUN, f"{self.overruns_in_row} overruns in a row"
        if watch_app and app_heartbeat_age_s > self._app_timeout:
            return FaultCode.APP_HEARTBEAT_LOST, (
                f"app heartbeat {app_heartbeat_age_s:.3f} s old (limit {self._app_timeout:g} s)"
            )
        if limit_flags:
            return FaultCode.LIMIT_SWITCH, f"limit switch flags {limit_flags:#b}"
        if len(pos) != self.n_actuators:
            return FaultCode.DRIVER_FAULT, (
                f"driver reports {len(pos)} actuators, expected {self.n_actuators}"
            )
        if pos and (min(pos) < self._pos_lo or max(pos) > self._pos_hi):
            return FaultCode.ACTUATOR_TRAVEL, (
                f"actuator positions {_fmt(pos)} m outside [{self._pos_lo:g}, {self._pos_hi:g}] m"
            )
        tilt = self._tilt
        if pitch_rad > tilt or pitch_rad < -tilt or roll_rad > tilt or roll_rad < -tilt:
            return FaultCode.TILT_LIMIT, (
                f"pitch {math.degrees(pitch_rad):.2f}°, roll {math.degrees(roll_rad):.2f}° "
                f"beyond ±{math.degrees(tilt):.2f}°"
            )
        rate = self._tilt_rate
        if tilt_rate_p > rate or tilt_rate_p < -rate or tilt_rate_r > rate or tilt_rate_r < -rate:
            return FaultCode.TILT_RATE_LIMIT, (
                f"pitch rate {math.degrees(tilt_rate_p):.2f}°/s, roll rate "
                f"{math.degrees(tilt_rate_r):.2f}°/s beyond ±{math.degrees(rate):.2f}°/s"
            )
        hard = self._torque_hard
        if (
            pl > hard or pl < -hard or pr > hard or pr < -hard
            or tl > hard or tl < -hard or tr > hard or tr < -hard
        ):  # fmt: skip
            return FaultCode.TORQUE_LIMIT, (
                f"proposed {pl:.3f}/{pr:.3f} N·m, measured {tl:.3f}/{tr:.3f} N·m "
                f"beyond ±{hard:g} N·m"
            )
        # Before the speed limit: a count glitch makes the speed derived from it absurd too
        # (20 000 counts in a tick read as 170 m/s); the glitch is the cause to report.
        if primed:
            jump = self._jump_counts_per_s * (sample_dt if sample_dt > dt else dt)
            if dcl > jump or dcl < -jump or dcr > jump or dcr < -jump:
                return FaultCode.ENCODER_JUMP, (
                    f"encoder steps {dcl}/{dcr} counts in {dt * 1e3:.3f} ms "
                    f"(limit {jump:.0f} counts)"
                )
        vmax = self._speed
        vl = speed_left_mps
        vr = speed_right_mps
        if vl > vmax or vl < -vmax or vr > vmax or vr < -vmax:
            return FaultCode.SPEED_LIMIT, (
                f"roller speeds {vl:.3f}/{vr:.3f} m/s beyond ±{vmax:g} m/s"
            )
        if motion_active:
            return self._check_motion(t_s, vl, vr, tl, tr, pl, pr)
        return None

    def _check_motion(
        self, t_s: float, vl: float, vr: float, tl: float, tr: float, pl: float, pr: float
    ) -> Violation | None:
        osc = self._osc
        if not self._motion_primed:
            self._motion_primed = True
            self._accel_ref = (t_s, vl, vr)
            self._change_l_t = self._change_r_t = t_s
            osc[0].reset(pl)
            osc[1].reset(pr)
            osc[2].reset(vl)
            osc[3].reset(vr)
            return None
        t_ref, vl_ref, vr_ref = self._accel_ref
        span = t_s - t_ref
        if span >= self._accel_window:
            self._accel_ref = (t_s, vl, vr)
            limit = self._accel * span
            dvl = vl - vl_ref
            dvr = vr - vr_ref
            if dvl > limit or dvl < -limit or dvr > limit or dvr < -limit:
                # Counts frozen while the rim was moving: no rim stops that fast, a stuck
                # encoder's speed estimate does (seen: 1 m/s to 0 in 10 ms). Name the cause.
                stuck = self._stuck_at_speed("left", t_s, span, dvl, vl_ref, vl, tl)
                if stuck is None:
                    stuck = self._stuck_at_speed("right", t_s, span, dvr, vr_ref, vr, tr)
                if stuck is not None:
                    return stuck
                return FaultCode.ACCEL_LIMIT, (
                    f"roller accelerations {dvl / span:.1f}/{dvr / span:.1f} m/s² over "
                    f"{span * 1e3:.1f} ms beyond ±{self._accel:g} m/s²"
                )
        stale_s = self._stale_s
        frozen_l = t_s - self._change_l_t
        if frozen_l >= stale_s and self._is_stale(frozen_l, vl, tl):
            return FaultCode.ENCODER_STALE, _stale_detail("left", frozen_l, vl, tl)
        frozen_r = t_s - self._change_r_t
        if frozen_r >= stale_s and self._is_stale(frozen_r, vr, tr):
            return FaultCode.ENCODER_STALE, _stale_detail("right", frozen_r, vr, tr)
        if osc[0].update(pl, t_s) or osc[1].update(pr, t_s):
            return FaultCode.INSTABILITY, _osc_detail("torque", self.limits)
        if osc[2].update(vl, t_s) or osc[3].update(vr, t_s):
            return FaultCode.INSTABILITY, _osc_detail("speed", self.limits)
        return None

    def _stuck_at_speed(
        self, side: str, t_s: float, span_s: float, dv: float, v0: float, v: float, tq: float
    ) -> Violation | None:
        """An acceleration breach on ``side`` that its frozen counts explain: the rim was
        moving at the window's start (``v0``) and its counts have not changed for
        ``heartbeat_ticks`` ticks (cold path: only once the acceleration limit trips)."""
        limit = self._accel * span_s
        moving = self._stale_speed
        frozen = t_s - (self._change_l_t if side == "left" else self._change_r_t)
        if (
            (dv > limit or dv < -limit)
            and (v0 > moving or v0 < -moving)
            and frozen >= self._frozen_at_speed_s
        ):
            return FaultCode.ENCODER_STALE, (
                _stale_detail(side, frozen, v, tq)
                + f", its speed estimate fell {-dv:.3f} m/s in {span_s * 1e3:.1f} ms"
            )
        return None

    def _is_stale(self, frozen_s: float, speed_mps: float, torque_nm: float) -> bool:
        """Counts frozen ``frozen_s`` ≥ encoder_stale_s: implausible if moving or driving."""
        v = self._stale_speed
        if speed_mps > v or speed_mps < -v:
            return True
        q = self._stale_torque
        return frozen_s >= self._stale_drive_s and (torque_nm > q or torque_nm < -q)


def _stale_detail(side: str, frozen_s: float, speed_mps: float, torque_nm: float) -> str:
    return (
        f"{side} encoder frozen for {frozen_s * 1e3:.0f} ms at speed {speed_mps:.3f} m/s, "
        f"torque {torque_nm:.3f} N·m"
    )


def _lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """Discrete first-order low-pass gain: dt / (τ + dt) with τ = 1 / (2π f_c)."""
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (tau + dt_s)


def _osc_detail(signal: str, lim: SafetyLimits) -> str:
    band = (
        f"{lim.instability_torque_band_nm:g} N·m"
        if signal == "torque"
        else f"{lim.instability_speed_band_mps:g} m/s"
    )
    return (
        f"roller {signal} oscillating: {lim.instability_reversals} reversals larger than "
        f"{band} within {lim.instability_window_s:g} s"
    )


def _fmt(values: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{v:.4f}" for v in values) + ")"


def _name_non_finite(
    t_s: float,
    sensors: RigSensors,
    proposed: RigCommand,
    speed_left_mps: float,
    speed_right_mps: float,
    pitch_rad: float,
    roll_rad: float,
    app_heartbeat_age_s: float,
) -> str:
    """The slow path: say which inputs are not finite numbers."""
    named: list[tuple[str, float]] = [
        ("t_s", t_s),
        ("sensors.t_s", sensors.t_s),
        ("sensors.motor_left_torque_nm", sensors.motor_left_torque_nm),
        ("sensors.motor_right_torque_nm", sensors.motor_right_torque_nm),
        ("proposed.motor_left_torque_nm", proposed.motor_left_torque_nm),
        ("proposed.motor_right_torque_nm", proposed.motor_right_torque_nm),
        ("speed_left_mps", speed_left_mps),
        ("speed_right_mps", speed_right_mps),
        ("pitch_rad", pitch_rad),
        ("roll_rad", roll_rad),
        ("app_heartbeat_age_s", app_heartbeat_age_s),
    ]
    named += [(f"sensors.actuator_positions_m[{i}]", v) for i, v in enumerate(sensors[7])]
    named += [(f"proposed.actuator_setpoints_m[{i}]", v) for i, v in enumerate(proposed[2])]
    bad = [f"{name}={value!r}" for name, value in named if not _isfinite(value)]
    return "non-finite input: " + (", ".join(bad) if bad else "sum overflows")
