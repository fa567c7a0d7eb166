"""The loop's timing figures from its own telemetry: each sample carries ``lateness_us``
(wake-up minus deadline) and ``exec_us`` (the tick's duration).

Consecutive deadlines are one nominal period apart, so the measured period minus the
nominal one is the difference of consecutive latenesses: jitter = |Δ lateness|, the same
quantity ``wheelsim bench loop`` reports. A tick missed its deadline when it ended after
the next one: lateness + exec > period.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from engine.codes import TELEMETRY_FIELDS

_LATE = 1 + TELEMETRY_FIELDS.index("lateness_us")
_EXEC = 1 + TELEMETRY_FIELDS.index("exec_us")


def jitter_figures(rows: npt.NDArray[np.float64], rate_hz: float) -> dict[str, Any]:
    """Figures over telemetry rows (seq first, as ``Channel.recent_telemetry`` gives them)."""
    if len(rows) < 3:
        return {"samples": len(rows)}
    seq = rows[:, 0]
    late = rows[:, _LATE]
    contiguous = np.diff(seq) == 1  # only consecutive ticks give a period
    jitter = np.abs(np.diff(late))[contiguous]
    period_us = 1e6 / rate_hz
    p50, p99, p999 = (float(x) for x in np.percentile(jitter, [50, 99, 99.9]))
    return {
        "samples": len(rows),
        "window_s": round(len(rows) / rate_hz, 3),
        "jitter_p50_us": round(p50, 1),
        "jitter_p99_us": round(p99, 1),
        "jitter_p999_us": round(p999, 1),
        "jitter_max_us": round(float(jitter.max()), 1),
        "missed": int(np.count_nonzero(late + rows[:, _EXEC] > period_us)),
        "exec_p50_us": round(float(np.median(rows[:, _EXEC])), 1),
    }
