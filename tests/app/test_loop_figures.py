"""Loop figures from telemetry lateness, checked by hand, and the ring's recent window."""

from __future__ import annotations

import numpy as np

from app.services.loop_figures import jitter_figures
from engine.codes import N_FIELDS, TELEMETRY_FIELDS
from engine.live.channel import Channel

LATE = TELEMETRY_FIELDS.index("lateness_us")
EXEC = TELEMETRY_FIELDS.index("exec_us")


def _rows(lateness: list[float], exec_us: float = 40.0) -> np.ndarray:
    rows = np.zeros((len(lateness), 1 + N_FIELDS))
    rows[:, 0] = np.arange(len(lateness))
    rows[:, 1 + LATE] = lateness
    rows[:, 1 + EXEC] = exec_us
    return rows


def test_jitter_is_the_change_of_lateness_and_misses_overrun_the_period() -> None:
    # Periods: 1000+5, 1000-5, 1000+995 (late by a whole period), 1000-990.
    f = jitter_figures(_rows([10.0, 15.0, 10.0, 1005.0, 15.0]), 1000.0)
    assert f["jitter_max_us"] == 995.0
    assert f["jitter_p50_us"] == 497.5  # median of 5, 5, 990, 995
    assert f["missed"] == 1  # 1005 + 40 > 1000 µs
    assert f["samples"] == 5 and f["window_s"] == 0.005


def test_a_gap_in_seq_gives_no_period() -> None:
    rows = _rows([0.0, 0.0, 500.0, 500.0])
    rows[2:, 0] += 10  # ticks 2.. came after a gap: no period across it
    assert jitter_figures(rows, 1000.0)["jitter_max_us"] == 0.0


def test_recent_telemetry_reads_the_last_ticks_without_draining() -> None:
    ch = Channel.create(slots=64)
    try:
        for i in range(100):  # laps the 64-slot ring
            ch.write_telemetry(tuple(float(i) for _ in range(N_FIELDS)))
        rows = ch.recent_telemetry(10)
        assert rows[:, 0].tolist() == list(range(90, 100))
        assert rows[-1, 1] == 99.0
        assert len(ch.recent_telemetry(1000)) == 63  # at most slots − 1
        assert len(ch.drain_telemetry()) == 63  # the drain position did not move
    finally:
        ch.close()
