"""Tests of the virtual rider: profiles and their files, push timing, speed following,
descent braking, steering in a small closed loop, spin mode, end of route."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import re
from pathlib import Path

import pytest

from engine.rider import (
    RiderError,
    RiderProfile,
    VirtualRider,
    builtin_rider_names,
    describe_rider_fields,
    list_riders,
    load_rider,
    profile_from_dict,
    profile_to_dict,
)

DOCS = Path(__file__).resolve().parents[2] / "docs" / "rider-format.md"
DT_S = 0.001


def flat_rider(**changes: object) -> RiderProfile:
    """A rider with no jitter and no steering, always far below its target speed."""
    base = RiderProfile(
        name="test",
        push_frequency_hz=1.0,
        push_duration_s=0.45,
        peak_torque_nm=35.0,
        target_speed_mps=3.0,
        steer=False,
        jitter_frac=0.0,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


def series(
    rider: VirtualRider,
    t_end_s: float,
    dt_s: float = DT_S,
    speed_mps: float = 0.0,
    pitch_sin: float = 0.0,
) -> list[tuple[float, float, float]]:
    out = []
    for i in range(round(t_end_s / dt_s)):
        t = i * dt_s
        left, right = rider.torque_nm(t, 0.0, 0.0, 0.0, speed_mps, speed_mps, pitch_sin)
        out.append((t, left, right))
    return out


# -- push timing -----------------------------------------------------------------------------


def test_torque_is_zero_outside_contact_and_contact_starts_at_k_over_f() -> None:
    f_hz, d_s = 0.8, 0.5
    rider = VirtualRider(flat_rider(push_frequency_hz=f_hz, push_duration_s=d_s), [], seed=0)
    for t, left, right in series(rider, 10.0, dt_s=1e-4):
        phase_s = t % (1.0 / f_hz)
        if abs(phase_s) < 1e-6 or abs(phase_s - d_s) < 1e-6 or abs(phase_s - 1.25) < 1e-6:
            continue  # boundary samples: float rounding decides the side
        if phase_s > d_s:
            assert left == right == 0.0, t
        else:
            assert left > 0.0 and right > 0.0, t


def test_peak_at_mid_contact_and_half_sine_mean() -> None:
    rider = VirtualRider(flat_rider(), [], seed=0)
    data = series(rider, 5.0, dt_s=1e-4)
    # mid-contact of cycle k is at k + 0.225 s: the full peak, 35 N·m
    for k in range(5):
        i = round((k + 0.225) / 1e-4)
        assert data[i][1] == pytest.approx(35.0, abs=1e-9)
        assert data[i][2] == pytest.approx(35.0, abs=1e-9)
    # mean of a half-sine push over a cycle: 35 · (2/π) · 0.45 s · 1 Hz = 10.027 N·m
    mean_nm = sum(row[1] for row in data) / len(data)
    assert mean_nm == pytest.approx(35.0 * 2.0 / math.pi * 0.45 * 1.0, rel=1e-3)


def test_start_delay_shifts_the_rhythm() -> None:
    rider = VirtualRider(flat_rider(start_delay_s=2.0), [], seed=0)
    data = series(rider, 4.0)
    assert all(left == 0.0 for t, left, _ in data if t < 2.0)
    assert data[round(2.225 / DT_S)][1] == pytest.approx(35.0)


# -- reproducibility --------------------------------------------------------------------------


def test_same_seed_same_series_different_seed_differs() -> None:
    profile = flat_rider(jitter_frac=0.1)
    a = series(VirtualRider(profile, [], seed=7), 10.0)
    b = series(VirtualRider(profile, [], seed=7), 10.0)
    c = series(VirtualRider(profile, [], seed=8), 10.0)
    assert a == b
    assert a != c


def test_reset_replays_the_series() -> None:
    rider = VirtualRider(flat_rider(jitter_frac=0.1), [], seed=3)
    first = series(rider, 5.0)
    rider.reset()
    assert series(rider, 5.0) == first


# -- speed following --------------------------------------------------------------------------


@pytest.mark.parametrize("speed_mps", [1.1, 1.5])
def test_no_push_at_or_above_target(speed_mps: float) -> None:
    rider = VirtualRider(flat_rider(target_speed_mps=1.1), [], seed=0)
    assert all(left == right == 0.0 for _, left, right in series(rider, 5.0, speed_mps=speed_mps))


def test_peak_scales_with_speed_deficit() -> None:
    # 0.1 m/s short of 1.1 m/s at 4 per m/s: 40 % of the 35 N·m peak = 14 N·m, times the
    # force-velocity factor at 1.0 m/s with a 4 m/s hand speed limit: 14 · (1 − 1/4) = 10.5
    rider = VirtualRider(flat_rider(target_speed_mps=1.1), [], seed=0)
    data = series(rider, 1.0, speed_mps=1.0)
    assert data[225][1] == pytest.approx(10.5)
    assert min(row[1] for row in data) >= 0.0


# -- braking on descents ----------------------------------------------------------------------


def test_descent_braking_is_negative_bounded_and_rate_limited() -> None:
    profile = load_rider("descent_braking")
    rider = VirtualRider(dataclasses.replace(profile, steer=False), [], seed=0)
    data = series(rider, 3.0, speed_mps=1.5, pitch_sin=-0.05)
    # 40 N·m/(m/s) · (1.5 − 1.1) m/s = 16 N·m, capped at 15 N·m
    for _, left, right in data:
        assert -15.0 <= left <= 0.0 and -15.0 <= right <= 0.0
    steps = [abs(b[1] - a[1]) for a, b in itertools.pairwise(data)]
    # first-order build-up with τ = 0.15 s: at most 15 N·m · 1 ms / 0.15 s = 0.1 N·m per tick
    assert max(steps) <= 0.1 + 1e-12
    assert data[-1][1] == pytest.approx(-15.0, rel=1e-3)


def test_no_braking_on_the_flat_or_below_target() -> None:
    rider = VirtualRider(dataclasses.replace(load_rider("descent_braking"), steer=False), [], 0)
    assert all(left == 0.0 for _, left, _ in series(rider, 2.0, speed_mps=1.5, pitch_sin=0.0))
    rider = VirtualRider(dataclasses.replace(load_rider("descent_braking"), steer=False), [], 0)
    data = series(rider, 2.0, speed_mps=1.15, pitch_sin=-0.05)  # within the 0.1 m/s margin
    assert all(left >= 0.0 for _, left, _ in data)


def test_braking_never_drives_backwards() -> None:
    rider = VirtualRider(dataclasses.replace(load_rider("descent_braking"), steer=False), [], 0)
    series(rider, 2.0, speed_mps=1.5, pitch_sin=-0.05)
    left, right = rider.torque_nm(2.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.05)
    assert left == 0.0 and right == 0.0  # at rest, hand friction holds but does not push


# -- steering ---------------------------------------------------------------------------------


@pytest.mark.parametrize(("route_y_m", "left_is_weaker"), [(2.0, True), (-2.0, False)])
def test_route_to_the_left_pushes_right_harder(route_y_m: float, left_is_weaker: bool) -> None:
    profile = flat_rider(steer=True)
    rider = VirtualRider(profile, [(0.0, 0.0), (5.0, route_y_m), (20.0, route_y_m)], seed=0)
    data = series(rider, 0.3)
    _, left, right = data[225]
    assert (left < right) is left_is_weaker
    assert left >= 0.0 and right >= 0.0


def test_a_sharp_turn_drags_the_inner_rim_even_while_pushing() -> None:
    # Heading east at 0.8 m/s, below its 1.1 m/s target (so pushing), the route turns
    # north: the rider holds the left rim (a negative torque) as well as pushing the right.
    # A push alone at cruise effort cannot turn a 90 kg chair through a 3 m corner.
    profile = dataclasses.replace(load_rider("steady"), jitter_frac=0.0)
    rider = VirtualRider(profile, [(0.0, 0.0), (1.0, 0.0), (1.0, 10.0)], seed=0)
    lefts, rights = [], []
    for i in range(600):
        left, right = rider.torque_nm(i * DT_S, 1.0, 0.0, 0.0, 0.8, 0.8, 0.0)
        lefts.append(left)
        rights.append(right)
    assert min(lefts) < -1.0  # dragging the inner (left) rim
    assert max(rights) > 5.0  # and pushing the outer one
    assert max(lefts) <= 0.0


def test_asymmetric_rider_on_route_pushes_its_raw_asymmetry() -> None:
    # on the route and on heading, nothing learned yet: right/left = 1 − 0.25 exactly
    profile = dataclasses.replace(load_rider("asymmetric"), jitter_frac=0.0, target_speed_mps=3.0)
    rider = VirtualRider(profile, [(0.0, 0.0), (20.0, 0.0)], seed=0)
    _, left, right = series(rider, 0.3)[225]
    assert right / left == pytest.approx(0.75)


def unicycle(rider: VirtualRider, t_end_s: float, track_m: float = 0.56) -> dict[str, float]:
    """Each wheel: v̇ = τ/(r·m) − v/T (45 kg per side, r = 0.3 m, T = 5 s); then v, ω, pose."""
    x = y = heading = v_left = v_right = 0.0
    max_abs_y = 0.0
    for i in range(round(t_end_s / DT_S)):
        tau_left, tau_right = rider.torque_nm(i * DT_S, x, y, heading, v_left, v_right, 0.0)
        v_left += (tau_left / (0.3 * 45.0) - v_left / 5.0) * DT_S
        v_right += (tau_right / (0.3 * 45.0) - v_right / 5.0) * DT_S
        v = 0.5 * (v_left + v_right)
        x += v * math.cos(heading) * DT_S
        y += v * math.sin(heading) * DT_S
        heading += (v_right - v_left) / track_m * DT_S
        max_abs_y = max(max_abs_y, abs(y))
    return {"x": x, "y": y, "max_abs_y": max_abs_y, "speed": 0.5 * (v_left + v_right)}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_asymmetric_rider_keeps_to_a_straight_route(seed: int) -> None:
    rider = VirtualRider(load_rider("asymmetric"), [(0.0, 0.0), (20.0, 0.0)], seed=seed)
    end = unicycle(rider, 40.0)
    assert end["max_abs_y"] < 0.5
    assert rider.finished
    assert end["x"] == pytest.approx(20.0, abs=1.5)
    assert abs(end["speed"]) < 0.01  # braked to rest at the end
    # the learned split adds to the weak right side: balance needs 0.75(1 + u) = 1 − u,
    # u = 0.25/1.75 = 0.143
    # Balance point 0.25/1.75 = 0.143 for equal wheel speeds; turning and the
    # force-velocity factor move it a little.
    assert 0.08 < rider.steer_trim < 0.25


def test_symmetric_rider_follows_a_corner_and_stops_at_the_end() -> None:
    route = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)]
    rider = VirtualRider(load_rider("steady"), route, seed=0)
    end = unicycle(rider, 40.0)
    assert rider.finished
    assert math.hypot(end["x"] - 10.0, end["y"] - 10.0) < 1.5
    assert abs(end["speed"]) < 0.01


def test_round_trips_turn_back_at_the_end_and_never_finish() -> None:
    route = [(0.0, 0.0), (10.0, 0.0)]
    rider = VirtualRider(dataclasses.replace(load_rider("laps"), jitter_frac=0.0), route, seed=0)
    end = unicycle(rider, 60.0)
    assert not rider.finished
    assert rider.laps >= 2  # there, back, there again at ~1.1 m/s over 60 s
    assert -2.0 < end["x"] < 12.0 and end["max_abs_y"] < 3.0
    assert abs(end["speed"]) > 0.3  # still riding
    once = VirtualRider(dataclasses.replace(load_rider("laps"), jitter_frac=0.0), route, seed=0)
    first = unicycle(once, 14.0)
    assert once.laps == 1  # reached the far end, riding back west
    once.reset()  # the route runs east again, as at the start
    assert once.laps == 0
    assert unicycle(once, 14.0) == first and once.laps == 1


def test_after_the_route_end_the_rider_only_brakes() -> None:
    rider = VirtualRider(flat_rider(steer=True), [(0.0, 0.0), (5.0, 0.0)], seed=0)
    for i in range(2000):
        left, right = rider.torque_nm(i * DT_S, 4.5, 0.0, 0.0, 1.0, 1.0, 0.0)
        assert rider.finished
        assert left <= 0.0 and right <= 0.0
    assert left == pytest.approx(-10.0, rel=1e-3)  # 10 N·m per m/s at 1 m/s, under the 15 cap


# -- spin -------------------------------------------------------------------------------------


def test_spin_pushes_left_back_right_forward_then_stops() -> None:
    rider = VirtualRider(load_rider("spin"), [], seed=0)
    pushed = 0
    for _, left, right in series(rider, 25.0):
        assert left <= 0.0 <= right
        pushed += left < 0.0 < right
    assert pushed > 2500
    assert not rider.finished
    assert rider.torque_nm(25.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) == (0.0, 0.0)
    assert rider.finished  # stop_after_s = 25 s


# -- robustness -------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_give_finite_torques(bad: float) -> None:
    rider = VirtualRider(load_rider("descent_braking"), [(0.0, 0.0), (50.0, 0.0)], seed=0)
    for i in range(3000):
        t = i * DT_S
        args = [t, 1.0, 0.0, 0.0, 1.5, 1.5, -0.05]
        args[i % 7] = bad
        left, right = rider.torque_nm(*args)
        assert math.isfinite(left) and math.isfinite(right)


def test_route_points_must_be_finite() -> None:
    with pytest.raises(RiderError, match="route point 1"):
        VirtualRider(load_rider("steady"), [(0.0, 0.0), (math.nan, 1.0)], seed=0)


# -- profiles and files -----------------------------------------------------------------------


def test_builtin_riders_load() -> None:
    names = builtin_rider_names()
    assert names == ["asymmetric", "descent_braking", "gentle", "laps", "spin", "sprint", "steady"]
    for name in names:
        assert load_rider(name).name == name
    assert load_rider("steady").push_frequency_hz == 1.0
    assert load_rider("steady").target_speed_mps == 1.1
    assert load_rider("gentle").push_frequency_hz == 0.8
    assert load_rider("gentle").target_speed_mps == 0.8
    assert load_rider("sprint").target_speed_mps == 1.8
    assert load_rider("asymmetric").side_peaks_nm == (35.0, 26.25)
    assert load_rider("spin").mode == "spin"
    assert [row["name"] for row in list_riders()] == names


def test_profile_round_trips_through_a_dict() -> None:
    profile = load_rider("descent_braking")
    assert profile_from_dict(json.loads(json.dumps(profile_to_dict(profile)))) == profile


def test_side_peaks_put_the_full_peak_on_the_stronger_side() -> None:
    assert flat_rider(asymmetry=0.25).side_peaks_nm == (28.0, 35.0)
    assert flat_rider(asymmetry=-0.5).side_peaks_nm == (35.0, 17.5)


BAD_DOCS = [
    ({"peak_torque_nm": 500}, "peak_torque_nm = 500 is out of range: allowed 5 to 120 N·m"),
    ({"asymmetry": 0.9}, "asymmetry = 0.9 is out of range: allowed -0.5 to 0.5"),
    ({"push_frequency_hz": 0.1}, "push_frequency_hz = 0.1 is out of range: allowed 0.3 to 2 Hz"),
    ({"push_duration_s": 0.9, "push_frequency_hz": 1.5}, "push_duration_s = 0.9 is out of range"),
    ({"target_speed_mps": "fast"}, "target_speed_mps must be a number"),
    ({"jitter_frac": float("nan")}, "jitter_frac must be finite"),
    ({"steer": "yes"}, "steer must be true or false"),
    ({"mode": "roll"}, "mode must be 'propel' or 'spin'"),
    ({"peak_torque": 30}, "unknown field 'peak_torque'"),
    ({"start_delay_s": 5, "stop_after_s": 2}, "stop_after_s = 2 is out of range"),
    ({"max_brake_torque_nm": 0}, "max_brake_torque_nm = 0 is out of range: allowed 1 to 60 N·m"),
]


@pytest.mark.parametrize(("doc", "message"), BAD_DOCS)
def test_bad_files_name_the_field(tmp_path: Path, doc: dict[str, object], message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(RiderError) as info:
        load_rider(path)
    text = str(info.value)
    assert message in text
    assert text.startswith("bad.json: ")
    assert "\n" not in text


def test_json_syntax_error_is_one_line_with_position(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{\n  "peak_torque_nm": 30,\n}\n', encoding="utf-8")
    with pytest.raises(RiderError, match=r"^broken\.json: invalid JSON at line 3, column 1: "):
        load_rider(path)


def test_unknown_builtin_lists_the_builtins() -> None:
    with pytest.raises(RiderError, match="unknown rider 'jog'; built-in riders: asymmetric"):
        load_rider("jog")


def test_name_defaults_to_the_file_stem(tmp_path: Path) -> None:
    path = tmp_path / "my_rider.json"
    path.write_text('{"peak_torque_nm": 30}', encoding="utf-8")
    assert load_rider(path).name == "my_rider"


def test_docs_cover_every_field_and_their_example_loads() -> None:
    text = DOCS.read_text(encoding="utf-8")
    for row in describe_rider_fields():
        assert f"`{row['name']}`" in text, row["name"]
    example = re.search(r"```json\n(.*?)```", text, re.S)
    assert example is not None
    profile_from_dict(json.loads(example.group(1)), "docs example")


def test_spin_rider_holds_the_spot_against_forward_drift() -> None:
    # Drifting forward at 0.1 m/s, the spin rider moves 5 × 0.1 = 50 % of its effort from
    # the forward (right) push to the backward (left) one: |left| / |right| = 1.5 / 0.5,
    # and the forward push also loses 0.1/4 to the force-velocity factor (the backward
    # one, against the motion, is not boosted): 3 / 0.975.
    rider = VirtualRider(dataclasses.replace(load_rider("spin"), jitter_frac=0.0), [], seed=0)
    data = series(rider, 1.0, speed_mps=0.1)
    peak = max(range(len(data)), key=lambda i: abs(data[i][1]))
    left, right = data[peak][1], data[peak][2]
    assert left < 0.0 < right
    assert -left / right == pytest.approx(3.0 / 0.975, rel=1e-6)
