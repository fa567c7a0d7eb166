"""Push detection on synthetic half-sine pushes at a constant 1 m/s: power = force [W]."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.analysis import Push, PushParams, find_pushes, rim_power
from tests.engine.analysis.synthetic import RATE_HZ, half_sine_pushes

STARTS = [0.5 + 1.2 * k for k in range(10)]  # cycle 1.2 s
PUSH_S = 0.4
PEAK_N = 100.0
RAW = PushParams(force_cutoff_hz=None, speed_cutoff_hz=None)


def _detect(
    force: np.ndarray,
    params: PushParams = RAW,
    active: np.ndarray | None = None,
    t: np.ndarray | None = None,
) -> tuple[Push, ...]:
    t = np.arange(len(force)) / RATE_HZ if t is None else t
    rim = rim_power(t, force, np.ones(len(force)), RATE_HZ, params)
    return find_pushes(t, rim, RATE_HZ, params, "left", active)


def test_half_sine_pushes_counted_timed_and_integrated_exactly() -> None:
    _, force = half_sine_pushes(13.0, STARTS, PUSH_S, PEAK_N, brake_n=20.0)
    pushes = _detect(force)
    assert len(pushes) == 10
    # Above 5 W onset where sin(πt/T) > 0.05: the push loses T·asin(0.05)/π at each end.
    a = math.asin(0.05)
    edge_s = PUSH_S * a / math.pi  # 6.37 ms
    for p, t0 in zip(pushes, STARTS, strict=True):
        assert p.start_s == pytest.approx(t0 + edge_s, abs=1.0 / RATE_HZ)
        assert p.push_time_s == pytest.approx(PUSH_S - 2 * edge_s, abs=2.0 / RATE_HZ)
        assert p.peak_force_n == pytest.approx(PEAK_N)  # the sample at the crest
        # ∫ F v dt over the clipped half-sine = (2 F T / π) cos(a), at v = 1 m/s
        assert p.work_j == pytest.approx(2 * PEAK_N * PUSH_S / math.pi * math.cos(a), rel=2e-3)
        assert p.mean_force_n == pytest.approx(p.work_j / p.push_time_s, rel=1e-9)
        assert p.smoothness == pytest.approx(p.mean_force_n / PEAK_N)
        assert p.smoothness == pytest.approx(
            2 / math.pi * math.cos(a) / (1 - 2 * a / math.pi), rel=5e-3
        )
    for p in pushes[:-1]:
        assert p.cycle_time_s == pytest.approx(1.2, abs=1e-9)
        assert p.recovery_time_s == pytest.approx(1.2 - p.push_time_s, abs=1e-9)
        assert p.negative_work_j == pytest.approx(-2.0, abs=1e-9)  # 20 N · 1 m/s · 0.1 s
    last = pushes[-1]
    assert last.cycle_time_s is None and last.recovery_time_s is None
    assert last.negative_work_j is None  # its cycle never closes
    assert [p.number for p in pushes] == list(range(1, 11))


def test_filtering_keeps_counts_and_timing() -> None:
    _, force = half_sine_pushes(13.0, STARTS, PUSH_S, PEAK_N)
    raw = _detect(force)
    filtered = _detect(force, PushParams())  # 15 Hz force, 6 Hz speed (constant here)
    assert len(filtered) == len(raw) == 10
    for r, f in zip(raw, filtered, strict=True):
        assert f.start_s == pytest.approx(r.start_s, abs=0.01)
        assert f.end_s == pytest.approx(r.end_s, abs=0.01)
        assert f.work_j == pytest.approx(r.work_j, rel=0.01)
        assert f.peak_force_n == pytest.approx(PEAK_N, rel=0.02)


def test_threshold_decides_whether_onset_decides_where() -> None:
    _, weak = half_sine_pushes(4.0, [0.5, 2.0], PUSH_S, 15.0)  # peaks at 15 W
    assert _detect(weak) == ()  # default threshold 20 W
    found = _detect(
        weak, PushParams(power_threshold_w=10.0, force_cutoff_hz=None, speed_cutoff_hz=None)
    )
    assert len(found) == 2
    # The onset is still 5 W: sin > 1/3, so the push loses T·asin(1/3)/π at each end.
    edge_s = PUSH_S * math.asin(1 / 3) / math.pi
    assert found[0].push_time_s == pytest.approx(PUSH_S - 2 * edge_s, abs=2.0 / RATE_HZ)


def test_a_spike_shorter_than_min_push_is_not_a_push() -> None:
    force = np.zeros(2000)
    force[500:530] = 200.0  # 30 ms at 200 W
    assert _detect(force) == ()
    force[1000:1060] = 200.0  # 60 ms
    (push,) = _detect(force)
    assert push.start_s == pytest.approx(1.0) and push.push_time_s == pytest.approx(0.060)
    assert push.work_j == pytest.approx(12.0)  # 200 W · 0.060 s


def test_inactive_samples_and_gaps_cut_pushes() -> None:
    _, force = half_sine_pushes(5.0, [0.5, 2.0, 3.5], PUSH_S, PEAK_N)
    active = np.ones(len(force), dtype=bool)
    active[1900:3000] = False  # paused over the second push
    pushes = _detect(force, active=active)
    assert [round(p.start_s, 1) for p in pushes] == [0.5, 3.5]
    t = np.arange(len(force)) / RATE_HZ
    t[3700:] += 10.0  # samples lost in the middle of the third push
    split = _detect(force, t=t)
    assert len(split) == 4  # the third push is seen as two, neither across the gap
    assert split[2].end_s <= 3.7 + 1e-9 and split[3].start_s >= 13.7 - 1e-9


@pytest.mark.parametrize(
    "kwargs",
    [
        {"power_threshold_w": -1.0},
        {"power_threshold_w": math.nan},
        {"onset_power_w": 30.0},  # above the 20 W threshold
        {"force_cutoff_hz": 0.0},
        {"min_push_s": math.inf},
    ],
)
def test_bad_parameters_are_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        PushParams(**kwargs)


def test_cutoff_above_nyquist_is_refused() -> None:
    with pytest.raises(ValueError, match="half the rate"):
        _detect(np.zeros(100), PushParams(force_cutoff_hz=600.0))
