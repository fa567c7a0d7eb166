"""Roller speed controllers (PID and LQR) with integral action and anti-windup.

Both take the speed error, the feedforward rim force and the rim force limit each tick,
and return the total rim force to command. Anti-windup is conditional integration: while
the command is saturated, the integrator does not integrate in the direction that would
push it further into saturation. Gains come from :mod:`engine.control_design`.
"""

from __future__ import annotations

import math
from typing import Protocol

from engine.control_design import LqrGains, PidGains


class SpeedController(Protocol):
    def reset(self) -> None: ...

    def update(self, error_mps: float, feedforward_n: float, limit_n: float) -> float:
        """Total rim force [N] for speed error e = target − measured [m/s]."""
        ...


class PidSpeedController:
    """u = ff + kp e + ki ∫e (kd unused by default, see control_design)."""

    def __init__(self, gains: PidGains, dt_s: float) -> None:
        self.gains = gains
        self._dt = dt_s
        self._kp = gains.kp
        self._ki = gains.ki
        self.integral = 0.0  # ∫e dt [m]
        self.saturated = False

    def reset(self) -> None:
        self.integral = 0.0
        self.saturated = False

    def update(self, error_mps: float, feedforward_n: float, limit_n: float) -> float:
        candidate = self.integral + error_mps * self._dt
        u = feedforward_n + self._kp * error_mps + self._ki * candidate
        if u > limit_n:
            self.saturated = True
            if error_mps < 0.0:
                self.integral = candidate
            return limit_n
        if u < -limit_n:
            self.saturated = True
            if error_mps > 0.0:
                self.integral = candidate
            return -limit_n
        self.saturated = False
        self.integral = candidate
        return u


class LqrSpeedController:
    """u = ff − K·[∫(v − w) dt, v − w, F_fb], F_fb the lagged feedback force (modelled)."""

    def __init__(self, gains: LqrGains, dt_s: float, lag_s: float) -> None:
        self.gains = gains
        self._dt = dt_s
        self._k_int = gains.k_int
        self._k_err = gains.k_err
        self._k_force = gains.k_force
        self._lag_keep = math.exp(-dt_s / lag_s) if lag_s > 0.0 else 0.0
        self.integral = 0.0  # ∫(v − w) dt [m]
        self.force_fb_n = 0.0
        self.saturated = False

    def reset(self) -> None:
        self.integral = 0.0
        self.force_fb_n = 0.0
        self.saturated = False

    def update(self, error_mps: float, feedforward_n: float, limit_n: float) -> float:
        e = -error_mps  # the design's state is v − w
        candidate = self.integral + e * self._dt
        u_fb = -(self._k_int * candidate + self._k_err * e + self._k_force * self.force_fb_n)
        u = feedforward_n + u_fb
        if u > limit_n:
            self.saturated = True
            if e > 0.0:
                self.integral = candidate
            u = limit_n
        elif u < -limit_n:
            self.saturated = True
            if e < 0.0:
                self.integral = candidate
            u = -limit_n
        else:
            self.saturated = False
            self.integral = candidate
        # The motor lag acts on the feedback share as on the rest.
        keep = self._lag_keep
        self.force_fb_n = keep * self.force_fb_n + (1.0 - keep) * (u - feedforward_n)
        return u
