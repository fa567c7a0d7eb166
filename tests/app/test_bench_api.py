"""``wheelsim bench api``: the jitter arithmetic on hand-made ticks, and one tiny real run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.bench_api_loop import LoopFigures, loop_figures, wake_times_us
from app.cli.main import main

PERIOD_US = 1000.0


def _figures(seq: list[int], lateness_us: list[float], exec_us: list[float]) -> LoopFigures:
    return loop_figures(
        np.array(seq, dtype=float),
        np.array(lateness_us, dtype=float),
        np.array(exec_us, dtype=float),
        PERIOD_US,
    )


def test_jitter_is_the_change_of_lateness_between_ticks() -> None:
    # Wake-ups at 10, 1030, 2020, 3020, 4025 µs: periods 1020, 990, 1000, 1005.
    f = _figures([0, 1, 2, 3, 4], [10, 30, 20, 20, 25], [50] * 5)
    assert f.ticks == 5
    assert f.max_us == pytest.approx(20.0)
    assert f.p50_us == pytest.approx(10.0)  # of 0, 5, 10, 20 (nearest rank, upper)
    assert (f.late_ticks, f.skipped_slots, f.seq_gaps, f.overruns, f.missed) == (0, 0, 0, 0, 0)


def test_a_long_tick_skips_slots_and_they_count_as_missed() -> None:
    # Tick 1 wakes at 4500 µs (deadline 1000) and ends at 4600: past 2000 and 3000, so the
    # loop skips two slots and tick 2's deadline is 4000; it wakes at 4700 (lateness 700).
    # Periods: 4500 and 200, so the jitter is 3500 and 800.
    f = _figures([0, 1, 2], [0, 3500, 700], [50, 100, 50])
    assert f.max_us == pytest.approx(3500.0)
    assert f.p50_us == pytest.approx(3500.0)  # of 800, 3500 (upper)
    assert f.skipped_slots == 2
    assert f.late_ticks == 1
    assert f.overruns == 1
    assert f.missed == 3


def test_wake_times_are_rebuilt_from_the_deadlines_with_the_skipped_slots() -> None:
    # The same three ticks: deadlines 0, 1000 and (two slots skipped) 4000 µs.
    wake = wake_times_us(
        np.array([0.0, 1.0, 2.0]),
        np.array([0.0, 3500.0, 700.0]),
        np.array([50.0, 100.0, 50.0]),
        PERIOD_US,
    )
    assert wake.tolist() == pytest.approx([0.0, 4500.0, 4700.0])


def test_pairs_across_a_seq_gap_are_left_out() -> None:
    f = _figures([0, 1, 3, 4], [0, 10, 500, 510], [50] * 4)
    assert f.max_us == pytest.approx(10.0)
    assert f.seq_gaps == 1
    assert f.missed == 1


def test_too_few_ticks_give_no_figures() -> None:
    f = _figures([7], [3.0], [50.0])
    assert f.ticks == 1 and math.isnan(f.p99_us)


@pytest.mark.slow
def test_bench_api_runs_tiny(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["bench", "api", "--clients", "3", "--seconds", "2", "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    out = json.loads(captured.out)
    assert out["clients"] == 3 and out["seconds"] == 2.0
    assert out["requests"] > 0
    assert out["errors"] == 0, out["status_counts"]
    assert out["rps"] > 0.0
    assert set(out["latency_ms"]) == {"p50", "p95", "p99", "max"}
    for phase in ("loop_idle", "loop_load"):
        loop = out[phase]
        # Ticks were recorded in each window (how many is the VM's business: a 0.5 s stall
        # of this machine left 923 of ~2000 once — no timing assertion here).
        assert loop["ticks"] > 100, loop
        for key in ("p50", "p99", "p999", "max"):
            value = loop["jitter_us"][key]
            assert value is not None and math.isfinite(value) and value >= 0.0, (phase, key)
        assert loop["missed"] >= 0
    for key in ("jitter_ratio_p99", "jitter_ratio_p999"):
        assert out[key] is not None and out[key] >= 0.0
    assert out["targets"] == {"api_p99_ms": 50.0, "jitter_ratio_max": 1.10}
    assert set(out["met"]) == {
        "api_p99",
        "jitter_p99",
        "jitter_p999",
        "no_errors",
        "loop_kept_running",
        "all",
    }
    assert out["server"]["exit_code"] is not None  # the server was shut down
