"""Synthetic roller signals with pushes whose count, timing and work are known by hand."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
RATE_HZ = 1000.0


def half_sine_pushes(
    duration_s: float,
    starts_s: list[float],
    push_s: float,
    peak_n: float,
    brake_n: float = 0.0,
    brake_after_s: float = 0.6,
    brake_s: float = 0.1,
) -> tuple[F64, F64]:
    """Time [s] and force [N]: a half-sine of ``peak_n`` and ``push_s`` at each start, and
    optionally a rectangular ``-brake_n`` for ``brake_s`` starting ``brake_after_s`` in."""
    n = round(duration_s * RATE_HZ)
    t = np.arange(n) / RATE_HZ
    force = np.zeros(n)
    for t0 in starts_s:
        i0 = round(t0 * RATE_HZ)
        k = np.arange(round(push_s * RATE_HZ) + 1)
        force[i0 + k] = peak_n * np.sin(math.pi * k / (push_s * RATE_HZ))
        if brake_n:
            b0 = round((t0 + brake_after_s) * RATE_HZ)
            force[b0 : b0 + round(brake_s * RATE_HZ)] = -brake_n
    return t, force
