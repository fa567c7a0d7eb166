"""Zero-phase low-pass filtering of uniformly sampled signals that may have gaps.

A recording can lose samples (a telemetry gap is an event of its own); a filter run across
a gap would smear one side into the other, so each contiguous run is filtered on its own.
The filter is a Butterworth low-pass applied forwards and backwards (no phase lag, so a
push's timing is not shifted; the magnitude response is the square of the single pass).
"""

from __future__ import annotations

import itertools

import numpy as np
import numpy.typing as npt
from scipy.signal import butter, sosfiltfilt

F64 = npt.NDArray[np.float64]
GAP_FACTOR = 1.5
"""A step in time longer than this many sample periods is a gap."""


def contiguous_runs(t_s: F64, rate_hz: float) -> list[slice]:
    """Slices of ``t_s`` whose successive samples are at most ``GAP_FACTOR`` periods apart."""
    n = len(t_s)
    if n == 0:
        return []
    breaks = np.flatnonzero(np.diff(t_s) > GAP_FACTOR / rate_hz) + 1
    edges = [0, *breaks.tolist(), n]
    return [slice(a, b) for a, b in itertools.pairwise(edges)]


def lowpass(
    x: F64, rate_hz: float, cutoff_hz: float | None, runs: list[slice], order: int = 2
) -> F64:
    """``x`` low-passed at ``cutoff_hz`` [Hz] run by run; ``None`` returns a copy.

    Raises ``ValueError`` unless ``0 < cutoff_hz < rate_hz / 2``.
    """
    out = np.array(x, dtype=np.float64)
    if cutoff_hz is None:
        return out
    if not 0.0 < cutoff_hz < rate_hz / 2.0:
        raise ValueError(
            f"cutoff {cutoff_hz!r} Hz must lie between 0 and half the rate ({rate_hz / 2:g} Hz)"
        )
    sos = butter(order, cutoff_hz, btype="low", fs=rate_hz, output="sos")
    pad = 3 * (2 * len(sos) + 1)
    for run in runs:
        seg = out[run]
        if len(seg) < 2:
            continue
        out[run] = sosfiltfilt(sos, seg, padlen=min(pad, len(seg) - 1))
    return out
