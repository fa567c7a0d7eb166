"""The virtual rider: a scripted person in the chair, closed-loop on what they perceive.

:class:`VirtualRider` turns a :class:`~engine.rider_profile.RiderProfile` into left and
right hand-rim torques, so the whole product runs without a patient or hardware. It sees
what a person in the chair sees: their own wheel speeds, the slope they feel and their pose
in the virtual world on screen. It pushes in half-sine strokes whose peak is set at the start
of each cycle from the speed deficit, brakes with hand friction on descents, steers along
the route by pure pursuit (a torque split while pushing, a one-sided rim drag while coasting,
and a slowly learned trim that cancels a weak side), and at the end of its task brakes to
rest and lets go. :meth:`VirtualRider.torque_nm` runs every tick of the control loop: the
per-tick path is a handful of float operations; perception (route progress, heading error,
the decision to brake) is refreshed at 100 Hz, well above a person's reaction bandwidth,
and random numbers are drawn only when a push cycle starts, so a seed fixes the series.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from math import sin

from engine.rider_profile import (
    RiderError,
    RiderProfile,
    builtin_rider_names,
    describe_rider_fields,
    list_riders,
    load_rider,
    profile_from_dict,
    profile_to_dict,
)

__all__ = [
    "RiderError",
    "RiderProfile",
    "VirtualRider",
    "builtin_rider_names",
    "describe_rider_fields",
    "list_riders",
    "load_rider",
    "profile_from_dict",
    "profile_to_dict",
]

PERCEPTION_PERIOD_S = 0.01  # route, heading error and braking decisions refresh at 100 Hz
DESCENT_PITCH_SIN = -0.01  # sin(pitch) below which the rider feels a descent
END_RADIUS_M = 1.0  # the route is done within this distance of its last point
STEER_DRAG_THRESHOLD_RAD = 0.2  # heading error that makes the rider drag the inner rim
TRIM_LEARN_MAX_RAD = 0.2  # the trim learns only while tracking, not through corners
TRIM_MAX = 0.5  # largest learned torque split
STOP_GAIN_NM_PER_MPS = 10.0  # stopping friction per m/s of wheel speed (capped by the profile)
# Hand friction fades out linearly below max/FRICTION_FADE m/s: it opposes motion and can
# never drive a wheel backwards (and the fade avoids chatter about zero speed).
FRICTION_FADE_NM_PER_MPS = 100.0
YAW_RATE_SMOOTHING_S = 0.05  # first-order filter on the perceived yaw rate
MAX_STEP_S = 0.1  # longest tick interval the friction filter integrates at once
MAX_SKIPPED_CYCLES = 10  # a longer gap between calls restarts the push rhythm
JITTER_CLIP = 2.0  # jitter draws are clipped to ±2 sigma


SPIN_HOLD_PER_MPS = 5.0
"""Spin mode: share of effort moved from the forward to the backward push per m/s of drift."""


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _clip(value: float, lo: float, hi: float) -> float:
    return lo if value < lo else hi if value > hi else value


class VirtualRider:
    """A rider following ``profile`` along ``route_xy_m`` (world x east, y north) [m].

    ``route_xy_m`` may be empty (no steering, no end of route). ``seed`` fixes the
    cycle-to-cycle jitter: the same seed and inputs give the same torque series.
    :meth:`torque_nm` is real-time safe: O(1) amortised, no allocation besides its result.
    """

    __slots__ = (
        "_brake_mag_nm",
        "_braking",
        "_contact_s",
        "_cum_m",
        "_cycle_end_s",
        "_cycle_left_nm",
        "_cycle_right_nm",
        "_cycle_start_s",
        "_drag_left_nm",
        "_drag_right_nm",
        "_finished",
        "_friction_left_nm",
        "_friction_on",
        "_friction_right_nm",
        "_hands_off",
        "_inv_hand_speed",
        "_inv_tau_per_s",
        "_last_perception_s",
        "_look_seg",
        "_next_perception_s",
        "_omega_radps",
        "_peak_left_nm",
        "_peak_right_nm",
        "_prev_heading_rad",
        "_progress_m",
        "_push_left_nm",
        "_push_right_nm",
        "_rng",
        "_route0",
        "_route_len_m",
        "_seed",
        "_seg",
        "_seg_len_m",
        "_spin",
        "_split",
        "_suppress_push",
        "_t_prev_s",
        "_trim",
        "_ux",
        "_uy",
        "_want_left_nm",
        "_want_right_nm",
        "_xs",
        "_yaw_rate_radps",
        "_ys",
        "heading_error_rad",
        "laps",
        "profile",
    )

    def __init__(
        self, profile: RiderProfile, route_xy_m: Sequence[tuple[float, float]], seed: int
    ) -> None:
        self.profile = profile
        self._seed = seed
        self._spin = profile.mode == "spin"
        self._peak_left_nm, self._peak_right_nm = profile.side_peaks_nm
        self._inv_tau_per_s = 1.0 / profile.brake_smoothing_s
        self._inv_hand_speed = 1.0 / profile.max_hand_speed_mps
        self._build_route(route_xy_m)
        self._route0 = (self._xs, self._ys)
        self.reset()

    def _build_route(self, route_xy_m: Sequence[tuple[float, float]]) -> None:
        xs: list[float] = []
        ys: list[float] = []
        for i, point in enumerate(route_xy_m):
            x, y = float(point[0]), float(point[1])
            if not (math.isfinite(x) and math.isfinite(y)):
                raise RiderError(f"route point {i} = {point!r} is not finite")
            if xs and math.hypot(x - xs[-1], y - ys[-1]) < 1e-6:
                continue  # repeated points have no direction
            xs.append(x)
            ys.append(y)
        self._xs, self._ys = xs, ys
        self._ux, self._uy, self._seg_len_m, self._cum_m = [], [], [], [0.0]
        for i in range(len(xs) - 1):
            length = math.hypot(xs[i + 1] - xs[i], ys[i + 1] - ys[i])
            self._ux.append((xs[i + 1] - xs[i]) / length)
            self._uy.append((ys[i + 1] - ys[i]) / length)
            self._seg_len_m.append(length)
            self._cum_m.append(self._cum_m[-1] + length)
        self._route_len_m = self._cum_m[-1]

    def reset(self) -> None:
        """Back to the state before the first tick (same seed, route progress at the start)."""
        if (self._xs, self._ys) != self._route0:  # turned back on a round trip
            self._build_route(list(zip(*self._route0, strict=True)))
        self._rng = random.Random(self._seed)
        self._cycle_start_s = -math.inf  # no cycle yet: the contact phase test fails
        self._cycle_end_s = self.profile.start_delay_s
        self._contact_s = 0.0
        self._omega_radps = 0.0
        self._cycle_left_nm = self._cycle_right_nm = 0.0
        self._push_left_nm = self._push_right_nm = 0.0
        self._want_left_nm = self._want_right_nm = 0.0
        self._friction_left_nm = self._friction_right_nm = 0.0
        self._drag_left_nm = self._drag_right_nm = 0.0
        self._brake_mag_nm = 0.0
        self._friction_on = False
        self._braking = False
        self._hands_off = True
        self._suppress_push = True
        self._finished = False
        self._split = 0.0
        self._trim = 0.0
        self.heading_error_rad = 0.0
        self.laps = 0
        """Ends of the route reached and turned back from (``round_trips``)."""
        self._seg = 0
        self._look_seg = 0
        self._progress_m = 0.0
        self._prev_heading_rad = math.nan
        self._yaw_rate_radps = 0.0
        self._next_perception_s = -math.inf
        self._last_perception_s = math.nan
        self._t_prev_s = math.nan

    def _turn_back(self) -> None:
        """``round_trips``: the route's end reached, ride it back from here. Rebuilds the
        route lists (an allocation once a lap, not a tick); the steering turns the chair."""
        self._build_route(list(zip(reversed(self._xs), reversed(self._ys), strict=True)))
        self._seg = self._look_seg = 0
        self._progress_m = 0.0
        self.laps += 1

    @property
    def finished(self) -> bool:
        """True once the task is done: the route's end reached, or ``stop_after_s`` passed."""
        return self._finished

    @property
    def steer_trim(self) -> float:
        """Learned torque split (right +, left −) that cancels a steady pull, in [−0.5, 0.5]."""
        return self._trim

    def torque_nm(
        self,
        t_s: float,
        x_m: float,
        y_m: float,
        heading_rad: float,
        speed_left_mps: float,
        speed_right_mps: float,
        pitch_sin: float,
    ) -> tuple[float, float]:
        """Hand-rim torques (left, right) [N·m] at time ``t_s``; positive pushes forward.

        Real-time safe. Non-finite inputs never produce non-finite torques: a non-finite
        time skips the tick, a non-finite pose or speed keeps the previous decisions.
        """
        if t_s >= self._next_perception_s:
            self._perceive(t_s, x_m, y_m, heading_rad, speed_left_mps, speed_right_mps, pitch_sin)
        if t_s >= self._cycle_end_s:
            self._new_cycle(t_s, speed_left_mps, speed_right_mps)
        phase_s = t_s - self._cycle_start_s
        if 0.0 <= phase_s < self._contact_s:
            envelope = sin(phase_s * self._omega_radps)
            left = envelope * self._push_left_nm
            right = envelope * self._push_right_nm
            # Force-velocity (Hill): a hand can only add force to a rim slower than it can
            # move; the push fades linearly to nothing at max_hand_speed_mps.
            inv_vmax = self._inv_hand_speed
            if left != 0.0:
                k = 1.0 - math.copysign(speed_left_mps, left) * inv_vmax
                left *= 0.0 if not k > 0.0 else (k if k < 1.0 else 1.0)
            if right != 0.0:
                k = 1.0 - math.copysign(speed_right_mps, right) * inv_vmax
                right *= 0.0 if not k > 0.0 else (k if k < 1.0 else 1.0)
        else:
            left = right = 0.0
        if self._friction_on:
            dt_s = t_s - self._t_prev_s
            if dt_s > 0.0:  # also false for NaN
                k = dt_s * self._inv_tau_per_s
                if k > 1.0:
                    k = 1.0
                self._friction_left_nm += (self._want_left_nm - self._friction_left_nm) * k
                self._friction_right_nm += (self._want_right_nm - self._friction_right_nm) * k
            fade = FRICTION_FADE_NM_PER_MPS * abs(speed_left_mps)
            left -= math.copysign(min(self._friction_left_nm, fade), speed_left_mps)
            fade = FRICTION_FADE_NM_PER_MPS * abs(speed_right_mps)
            right -= math.copysign(min(self._friction_right_nm, fade), speed_right_mps)
        self._t_prev_s = t_s
        return left, right

    # -- per cycle -------------------------------------------------------------------------

    def _new_cycle(self, t_s: float, speed_left_mps: float, speed_right_mps: float) -> None:
        p = self.profile
        rng = self._rng
        jitter = p.jitter_frac
        if not math.isfinite(t_s):
            return
        start_s = self._cycle_end_s
        if t_s - start_s > MAX_SKIPPED_CYCLES / p.push_frequency_hz:
            start_s = t_s  # a long gap in calls: restart the rhythm now
        while True:  # more than one pass only if the caller skipped whole cycles
            if jitter > 0.0:
                d_peak, d_period, d_contact = (
                    _clip(rng.gauss(0.0, 1.0), -JITTER_CLIP, JITTER_CLIP) * jitter for _ in range(3)
                )
            else:
                d_peak = d_period = d_contact = 0.0
            period_s = (1.0 + d_period) / p.push_frequency_hz
            contact_s = min(p.push_duration_s * (1.0 + d_contact), 0.95 * period_s)
            if start_s + period_s > t_s:
                break
            start_s += period_s
        self._cycle_start_s = start_s
        self._cycle_end_s = start_s + period_s
        self._contact_s = contact_s
        self._omega_radps = math.pi / contact_s
        if self._spin:
            speed = 0.5 * (speed_right_mps - speed_left_mps)
        else:
            speed = 0.5 * (speed_left_mps + speed_right_mps)
        effort = p.speed_gain_per_mps * (p.target_speed_mps - speed)
        effort = _clip(effort, 0.0, 1.0) if math.isfinite(effort) else 0.0
        scale = effort * (1.0 + d_peak)
        self._cycle_left_nm = scale * self._peak_left_nm
        self._cycle_right_nm = scale * self._peak_right_nm
        if self._spin:
            # Spinning a chair whose COM is ahead of the axle drives the axle forward
            # (v̇ = d ω²); a person spinning on the spot pulls back harder on the inner
            # wheel to stay put. Split the effort by the forward speed they feel.
            forward = 0.5 * (speed_left_mps + speed_right_mps)
            lean = _clip(SPIN_HOLD_PER_MPS * forward, -0.8, 0.8) if math.isfinite(forward) else 0.0
            self._cycle_left_nm *= 1.0 + lean
            self._cycle_right_nm *= 1.0 - lean
        self._update_push()

    def _update_push(self) -> None:
        if self._suppress_push:
            self._push_left_nm = self._push_right_nm = 0.0
        elif self._spin:
            self._push_left_nm = -self._cycle_left_nm
            self._push_right_nm = self._cycle_right_nm
        else:
            self._push_left_nm = self._cycle_left_nm * (1.0 - self._split)
            self._push_right_nm = self._cycle_right_nm * (1.0 + self._split)

    # -- perception, 100 Hz ----------------------------------------------------------------

    def _perceive(
        self,
        t_s: float,
        x_m: float,
        y_m: float,
        heading_rad: float,
        speed_left_mps: float,
        speed_right_mps: float,
        pitch_sin: float,
    ) -> None:
        if not (
            math.isfinite(t_s)
            and math.isfinite(x_m)
            and math.isfinite(y_m)
            and math.isfinite(heading_rad)
            and math.isfinite(speed_left_mps)
            and math.isfinite(speed_right_mps)
            and math.isfinite(pitch_sin)
        ):
            return
        p = self.profile
        dt_s = _clip(t_s - self._last_perception_s, 0.0, MAX_STEP_S)
        if not math.isfinite(dt_s):
            dt_s = 0.0
        self._last_perception_s = t_s
        self._next_perception_s = t_s + PERCEPTION_PERIOD_S
        self._hands_off = t_s < p.start_delay_s
        if p.stop_after_s is not None and t_s >= p.stop_after_s:
            self._finished = True
        speed_mps = 0.5 * (speed_left_mps + speed_right_mps)

        coasting = self._cycle_left_nm == 0.0 and self._cycle_right_nm == 0.0
        self._drag_left_nm = self._drag_right_nm = 0.0
        if p.steer and not self._spin and self._xs and not self._finished:
            self._steer(x_m, y_m, heading_rad, dt_s, coasting or self._braking)

        if self._finished or self._hands_off:
            self._braking = False
        elif p.brake_on_descent and not self._spin:
            descent = pitch_sin < DESCENT_PITCH_SIN
            if self._braking:
                self._braking = descent and speed_mps > p.target_speed_mps
            else:
                self._braking = descent and speed_mps > p.target_speed_mps + p.brake_margin_mps

        cap = p.max_brake_torque_nm
        if self._finished:
            # Brake to rest; the friction fade makes the torque zero once at rest.
            want_left = min(cap, STOP_GAIN_NM_PER_MPS * abs(speed_left_mps))
            want_right = min(cap, STOP_GAIN_NM_PER_MPS * abs(speed_right_mps))
        elif self._hands_off:
            want_left = want_right = 0.0
        else:
            brake = 0.0
            if self._braking:
                brake = p.brake_gain_nm_per_mps * (speed_mps - p.target_speed_mps)
            want_left = min(cap, brake + self._drag_left_nm)
            want_right = min(cap, brake + self._drag_right_nm)
        self._want_left_nm = want_left
        self._want_right_nm = want_right
        self._friction_on = (
            want_left > 0.0
            or want_right > 0.0
            or self._friction_left_nm > 1e-6
            or self._friction_right_nm > 1e-6
        )
        if not self._friction_on:
            self._friction_left_nm = self._friction_right_nm = 0.0
        self._suppress_push = self._finished or self._hands_off or self._braking
        self._update_push()

    def _steer(
        self, x_m: float, y_m: float, heading_rad: float, dt_s: float, coasting: bool
    ) -> None:
        p = self.profile
        xs, ys = self._xs, self._ys
        last = len(xs) - 1
        if last == 0:
            target_x, target_y = xs[0], ys[0]
            if math.hypot(x_m - target_x, y_m - target_y) < END_RADIUS_M:
                self._finished = True
        else:
            ux, uy, seg_len, cum = self._ux, self._uy, self._seg_len_m, self._cum_m
            seg = self._seg
            while True:  # the moving index: O(1) amortised, never a search of the route
                along_m = (x_m - xs[seg]) * ux[seg] + (y_m - ys[seg]) * uy[seg]
                if along_m > seg_len[seg] and seg < last - 1:
                    seg += 1
                    continue
                break
            self._seg = seg
            progress_m = cum[seg] + _clip(along_m, 0.0, seg_len[seg])
            if progress_m > self._progress_m:
                self._progress_m = progress_m
            aim_m = self._progress_m + p.lookahead_m
            look = max(self._look_seg, seg)
            while look < last - 1 and cum[look + 1] < aim_m:
                look += 1
            self._look_seg = look
            if aim_m >= self._route_len_m:
                target_x, target_y = xs[last], ys[last]
            else:
                ahead_m = aim_m - cum[look]
                target_x = xs[look] + ux[look] * ahead_m
                target_y = ys[look] + uy[look] * ahead_m
            near_end = math.hypot(x_m - xs[last], y_m - ys[last]) < END_RADIUS_M
            if near_end or along_m > seg_len[seg] or self._progress_m >= self._route_len_m:
                if p.round_trips:
                    self._turn_back()
                else:
                    self._finished = True
        err = _wrap(math.atan2(target_y - y_m, target_x - x_m) - heading_rad)
        self.heading_error_rad = err
        # The yaw rate the rider sees on screen; a push corrects the heading the chair will
        # have, not the one it has, or the turn overshoots (torque drives yaw acceleration).
        if dt_s > 0.0:
            turned = _wrap(heading_rad - self._prev_heading_rad) / dt_s
            if math.isfinite(turned):
                k = dt_s / (YAW_RATE_SMOOTHING_S + dt_s)
                self._yaw_rate_radps += (turned - self._yaw_rate_radps) * k
        self._prev_heading_rad = heading_rad
        err_ahead = err - p.steer_damping_s * self._yaw_rate_radps
        gain = p.steer_gain_per_rad
        if not coasting and abs(err) < TRIM_LEARN_MAX_RAD:
            self._trim = _clip(
                self._trim + gain * err * dt_s / p.steer_trim_time_s, -TRIM_MAX, TRIM_MAX
            )
        self._split = _clip(gain * err_ahead + self._trim, -1.0, 1.0)
        excess = abs(err_ahead) - STEER_DRAG_THRESHOLD_RAD
        if excess > 0.0:
            drag = p.steer_drag_nm_per_rad * excess
            if err_ahead > 0.0:
                self._drag_left_nm = drag  # hold the left rim to turn left
            else:
                self._drag_right_nm = drag
