"""Push detection per side from the roller data, and the figures of each push.

The user's rim power is the estimated hand-rim force times the measured rim speed,
``P = F · v`` [W], each low-passed first (force at 15 Hz, speed at 6 Hz, as wheelchair-
ergometry tools do). A **push** is a stretch where ``P`` stays above ``onset_power_w``
and somewhere reaches ``power_threshold_w`` (a hysteresis: the threshold decides *whether*
there is a push, the onset level *where* it starts and ends, so a push's time is not cut
short by a high threshold). The **recovery** is from a push's end to the next push's start
on the same side, the **cycle** from start to start. Sums are the rectangle rule over the
samples (each sample stands for one period ``1 / rate_hz``), so a reader can check them.

Per push: push, recovery and cycle time [s]; peak and mean force [N] and power [W] over the
push; work [J] (∫P dt over the push); negative work [J] (∫min(P, 0) dt over the whole
cycle: the hands braking the rim, ≤ 0; ``None`` for a side's last push, whose cycle never
closes — the session total is in the side's summary); smoothness = mean force / peak
force over the push (1 for a flat force, 2/π ≈ 0.64 for a half-sine; lower is a spikier,
harder push).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from engine.analysis.filters import contiguous_runs, lowpass

F64 = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class PushParams:
    """How pushes are found. Every value has a unit in its name; see the module docstring.

    The hysteresis follows worklab's ergometer push detection (start/stop at 5 W, a push
    only if its power peaks at 50 W or more). At a self-selected speed on a level floor a
    maintenance push peaks near 30 W (the virtual rider's, at 1.1 m/s on tile: 50 W found
    26 of its 45 left pushes, 20 W found 42), so the default threshold is 20 W; pass 50 to
    compare with worklab's figures. ``None`` cut-offs leave a signal unfiltered.
    """

    power_threshold_w: float = 20.0
    onset_power_w: float = 5.0
    min_push_s: float = 0.05
    force_cutoff_hz: float | None = 15.0
    speed_cutoff_hz: float | None = 6.0

    def __post_init__(self) -> None:
        for name in ("power_threshold_w", "onset_power_w", "min_push_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number ≥ 0, got {v!r}")
        if self.onset_power_w > self.power_threshold_w:
            raise ValueError(
                f"onset_power_w ({self.onset_power_w:g} W) must not exceed "
                f"power_threshold_w ({self.power_threshold_w:g} W)"
            )
        for name in ("force_cutoff_hz", "speed_cutoff_hz"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be a positive number of Hz or None, got {v!r}")


@dataclass(frozen=True)
class Push:
    """One push on one side; times are session-relative [s]. ``recovery_time_s``,
    ``cycle_time_s`` and ``negative_work_j`` are ``None`` for a side's last push (no next
    push to end the cycle)."""

    side: str
    number: int
    start_s: float
    end_s: float
    push_time_s: float
    recovery_time_s: float | None
    cycle_time_s: float | None
    peak_force_n: float
    mean_force_n: float
    peak_power_w: float
    mean_power_w: float
    work_j: float
    negative_work_j: float | None
    smoothness: float


@dataclass(frozen=True)
class RimSignals:
    """One side's filtered force [N], speed [m/s] and their product, the power [W]."""

    force_n: F64
    speed_mps: F64
    power_w: F64


def rim_power(
    t_s: F64, force_n: F64, speed_mps: F64, rate_hz: float, params: PushParams
) -> RimSignals:
    """Filter one side's force and speed (run by run across gaps) and form the power."""
    runs = contiguous_runs(t_s, rate_hz)
    force = lowpass(force_n, rate_hz, params.force_cutoff_hz, runs)
    speed = lowpass(speed_mps, rate_hz, params.speed_cutoff_hz, runs)
    return RimSignals(force, speed, force * speed)


def _runs_of(mask: Mask) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Start and end (exclusive) indices of the runs of True in ``mask``."""
    padded = np.concatenate(([False], mask, [False]))
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return edges[0::2], edges[1::2]


def find_pushes(
    t_s: F64,
    rim: RimSignals,
    rate_hz: float,
    params: PushParams,
    side: str,
    active: Mask | None = None,
) -> tuple[Push, ...]:
    """The pushes of one side. ``active`` marks the samples that count (the session
    running); a push never spans an inactive sample or a gap in ``t_s``."""
    n = len(t_s)
    dt = 1.0 / rate_hz
    power = rim.power_w
    ok = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    above = ok & (power > params.onset_power_w)
    gaps = np.flatnonzero(np.diff(t_s) > 1.5 * dt) + 1
    above[gaps] = False  # the first sample after a gap starts afresh
    starts, ends = _runs_of(above)
    kept: list[tuple[int, int]] = []
    min_samples = params.min_push_s * rate_hz - 1e-9
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        if b - a >= min_samples and float(power[a:b].max()) >= params.power_threshold_w:
            kept.append((a, b))
    negative = np.where(ok, np.minimum(power, 0.0), 0.0)
    neg_cum = np.concatenate(([0.0], np.cumsum(negative)))
    out: list[Push] = []
    for k, (a, b) in enumerate(kept):
        nxt = kept[k + 1][0] if k + 1 < len(kept) else None
        start_s = float(t_s[a])
        end_s = start_s + (b - a) * dt
        next_s = float(t_s[nxt]) if nxt is not None else None
        f = rim.force_n[a:b]
        p = power[a:b]
        peak_f = float(f.max())
        mean_f = float(f.mean())
        out.append(
            Push(
                side=side,
                number=k + 1,
                start_s=start_s,
                end_s=end_s,
                push_time_s=(b - a) * dt,
                recovery_time_s=None if next_s is None else next_s - end_s,
                cycle_time_s=None if next_s is None else next_s - start_s,
                peak_force_n=peak_f,
                mean_force_n=mean_f,
                peak_power_w=float(p.max()),
                mean_power_w=float(p.mean()),
                work_j=float(p.sum()) * dt,
                negative_work_j=None if nxt is None else float(neg_cum[nxt] - neg_cum[a]) * dt,
                smoothness=mean_f / peak_f if peak_f > 0.0 else 0.0,
            )
        )
    return tuple(out)
