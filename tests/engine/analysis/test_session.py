"""Session figures on a synthetic straight run at 1 m/s over known terrain stretches."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.analysis import (
    RouteSegment,
    SegmentParams,
    SessionSignals,
    analyse_session,
    segment_classes,
)
from engine.analysis.session import symmetry_index
from tests.engine.analysis.synthetic import RATE_HZ, half_sine_pushes

DURATION_S = 30.0
GRADE = 0.05  # 5 % between 10 s and 20 s


def _signals(
    left_starts: list[float], right_starts: list[float], offset_mps: float = 0.0
) -> SessionSignals:
    t, force_l = half_sine_pushes(DURATION_S, left_starts, 0.4, 100.0)
    _, force_r = half_sine_pushes(DURATION_S, right_starts, 0.4, 80.0)
    n = len(t)
    pitch = np.where((t >= 10.0) & (t < 20.0), math.atan(GRADE), 0.0)
    surface = np.where(t < 15.0, 0, 1)  # tile, then carpet
    ones = np.ones(n)
    return SessionSignals(
        rate_hz=RATE_HZ,
        t_s=t,
        running=np.ones(n, dtype=bool),
        x_m=t * 1.0,
        y_m=np.zeros(n),
        pitch_rad=pitch,
        roll_rad=np.zeros(n),
        speed_left_mps=ones + offset_mps,
        speed_right_mps=ones + offset_mps,
        target_left_mps=ones,
        target_right_mps=ones,
        force_left_n=force_l,
        force_right_n=force_r,
        surface=surface,
        surface_names=("tile", "carpet"),
    )


LEFT = [1.0 + 1.5 * k for k in range(18)]  # 18 pushes
RIGHT = [1.0 + 1.5 * k for k in range(12)]  # 12 pushes


def test_counts_frequency_distance_speed_and_symmetry() -> None:
    m = analyse_session(_signals(LEFT, RIGHT))
    assert (m.left.push_count, m.right.push_count) == (18, 12)
    assert m.running_s == pytest.approx(30.0)
    assert m.left.push_frequency_per_min == pytest.approx(36.0)  # 18 in half a minute
    assert m.left.mean_cycle_time_s == pytest.approx(1.5, abs=1e-9)
    assert m.distance_m == pytest.approx(30.0)  # 1 m/s × 30 000 samples of 1 ms
    assert m.mean_speed_mps == pytest.approx(1.0, abs=1e-4)
    assert m.peak_speed_mps == pytest.approx(1.0)
    assert m.symmetry.push_count_pct == pytest.approx(100 * 6 / 15)  # (18-12)/15 = 40 %
    # Peak forces 100 N and 80 N (filtered at 15 Hz: within 2 %): SI ≈ 100·20/90
    assert m.symmetry.peak_force_pct == pytest.approx(22.2, abs=1.0)
    assert len(m.pushes) == 30
    assert [p.start_s for p in m.pushes] == sorted(p.start_s for p in m.pushes)


def test_fidelity_is_the_pooled_rms_tracking_error_over_mean_speed() -> None:
    assert analyse_session(_signals(LEFT, RIGHT)).fidelity_rms_pct == pytest.approx(0.0)
    m = analyse_session(_signals(LEFT, RIGHT, offset_mps=0.02))
    assert m.fidelity_rms_pct == pytest.approx(2.0)


def test_segments_by_slope_and_surface() -> None:
    m = analyse_session(_signals(LEFT, RIGHT))
    got = [(s.slope, s.surface, round(s.start_s, 3), round(s.duration_s, 3)) for s in m.segments]
    assert got == [
        ("level", "tile", 0.0, 10.0),
        ("uphill", "tile", 10.0, 5.0),
        ("uphill", "carpet", 15.0, 5.0),
        ("level", "carpet", 20.0, 10.0),
    ]
    up = m.segments[1]
    assert up.mean_grade_pct == pytest.approx(5.0)
    assert up.distance_m == pytest.approx(5.0, abs=1e-9)
    # Pushes starting in [10, 15): left at 10, 11.5, 13, 14.5 (+6 ms onset)
    assert up.pushes_left == 4
    per_push_j = sum(p.work_j for p in m.pushes if p.side == "left") / 18
    assert up.work_left_j == pytest.approx(4 * per_push_j, rel=0.02)


def test_a_short_blip_joins_the_segment_before_it() -> None:
    sig = _signals(LEFT, RIGHT)
    pitch = sig.pitch_rad.copy()
    pitch[24_000:24_500] = -math.atan(GRADE)  # 0.5 s "downhill" inside the level carpet
    blip = SessionSignals(**{**vars(sig), "pitch_rad": pitch})
    m = analyse_session(blip, segment_params=SegmentParams(min_segment_s=2.0))
    assert [s.slope for s in m.segments] == ["level", "uphill", "uphill", "level"]
    assert m.segments[-1].duration_s == pytest.approx(10.0)
    assert m.segments[-1].mean_grade_pct == pytest.approx(-5.0 * 0.5 / 10.0)
    split = analyse_session(blip, segment_params=SegmentParams(min_segment_s=0.2))
    assert [s.slope for s in split.segments][-3:] == ["level", "downhill", "level"]


def test_only_running_samples_count() -> None:
    sig = _signals(LEFT, RIGHT)
    running = sig.running.copy()
    running[:10_000] = False  # homing and ready before the start
    m = analyse_session(SessionSignals(**{**vars(sig), "running": running}))
    assert m.running_s == pytest.approx(20.0)
    assert m.left.push_count == sum(1 for s in LEFT if s >= 10.0)
    assert m.segments[0].start_s == pytest.approx(10.0)
    assert m.recorded_s == pytest.approx(30.0)


def test_symmetry_index() -> None:
    assert symmetry_index(110.0, 90.0) == pytest.approx(20.0)
    assert symmetry_index(90.0, 110.0) == pytest.approx(-20.0)
    assert symmetry_index(0.0, 0.0) is None
    assert symmetry_index(None, 3.0) is None


def test_mismatched_lengths_are_refused() -> None:
    sig = _signals(LEFT, RIGHT)
    with pytest.raises(ValueError, match="x_m has 3 samples"):
        SessionSignals(**{**vars(sig), "x_m": np.zeros(3)})


def test_segment_classes_sum_time_and_effort_per_slope_and_surface() -> None:
    def seg(
        n: int, slope: str, surface: str, start: float, dur: float, grade: float
    ) -> RouteSegment:
        return RouteSegment(
            number=n, slope=slope, surface=surface, mean_grade_pct=grade,
            mean_cross_slope_pct=0.0, start_s=start, end_s=start + dur, duration_s=dur,
            distance_m=dur * 1.0, mean_speed_mps=1.0, work_left_j=10.0 * dur,
            work_right_j=5.0 * dur, pushes_left=n, pushes_right=1,
        )  # fmt: skip

    segments = (
        seg(1, "level", "tile", 0.0, 10.0, 0.0),
        seg(2, "uphill", "tile", 10.0, 4.0, 5.0),
        seg(3, "level", "tile", 14.0, 6.0, 0.0),
        seg(4, "uphill", "tile", 20.0, 12.0, 7.0),
    )
    level, uphill = segment_classes(segments)
    assert (level.slope, level.surface, level.segments) == ("level", "tile", 2)
    assert level.duration_s == 16.0 and level.distance_m == 16.0
    assert level.work_left_j == 160.0 and level.pushes_left == 1 + 3
    assert uphill.segments == 2 and uphill.duration_s == 16.0
    assert uphill.mean_grade_pct == pytest.approx((5.0 * 4 + 7.0 * 12) / 16)  # time-weighted
    assert uphill.work_right_j == 80.0 and uphill.pushes_right == 2


def test_the_metrics_carry_the_classes_of_their_segments() -> None:
    m = analyse_session(_signals(LEFT, RIGHT))
    assert [(k.slope, k.surface, k.duration_s) for k in m.segment_classes] == [
        ("level", "tile", pytest.approx(10.0)),
        ("uphill", "tile", pytest.approx(5.0)),
        ("uphill", "carpet", pytest.approx(5.0)),
        ("level", "carpet", pytest.approx(10.0)),
    ]
