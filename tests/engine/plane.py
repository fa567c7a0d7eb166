"""A uniform inclined plane: the terrain of the analytic test cases."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Plane:
    """z = gx·x + gy·y everywhere, with one surface."""

    gx: float = 0.0
    gy: float = 0.0
    rolling_resistance: float = 0.0
    turn_factor: float = 1.0

    @classmethod
    def grade(cls, grade: float, heading_rad: float = 0.0, crr: float = 0.0) -> Plane:
        """A plane rising with ``grade`` (rise/run) along ``heading_rad``."""
        return cls(grade * math.cos(heading_rad), grade * math.sin(heading_rad), crr)

    def sample(self, x_m: float, y_m: float) -> tuple[float, float, float, float]:
        return self.gx, self.gy, self.rolling_resistance, self.turn_factor
