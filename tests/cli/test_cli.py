"""The command line as a user meets it: JSON shapes, numbers, and one-line errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from app.cli.main import main


def run_json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> object:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_simulate_json_has_the_documented_fields(capsys: pytest.CaptureFixture[str]) -> None:
    out = run_json(capsys, ["simulate", "--scenario", "flat_corridor", "--duration", "4", "--json"])
    assert isinstance(out, dict)
    assert out["ticks"] == 4000  # 4 s at 1 kHz
    assert out["sim_s"] == pytest.approx(4.0)
    assert out["realtime_factor"] == pytest.approx(out["sim_s"] / out["wall_s"])
    assert out["distance_m"] > 1.0  # the steady rider gets going within 4 s
    fid = out["fidelity"]
    assert 0.0 <= fid["rms_speed_error_pct"] < 5.0
    assert fid["end_position_error_m"] >= 0.0
    params = out["parameters"]
    assert params["chair"]["mass_kg"] == 90.0
    assert params["control"]["mode"] == "admittance"
    assert params["scenario"]["name"] == "flat_corridor"
    assert params["rider"]["name"] == "steady"
    assert "speed_controller_left" in params["controller_gains"]


def test_set_overrides_a_parameter(capsys: pytest.CaptureFixture[str]) -> None:
    out = run_json(
        capsys,
        ["simulate", "--duration", "1", "--set", "chair.mass_kg=70", "--rate", "2000", "--json"],
    )
    assert isinstance(out, dict)
    assert out["parameters"]["chair"]["mass_kg"] == 70.0
    assert out["ticks"] == 2000


def test_csv_has_a_header_with_units_and_one_row_per_tick(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "run.csv"
    assert main(["simulate", "--duration", "0.5", "--out", str(path), "--json"]) == 0
    capsys.readouterr()
    with path.open() as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    for name in (
        "t_s",
        "x_m",
        "heading_rad",
        "pitch_rad",
        "roll_rad",
        "wheel_left_mps",
        "truth_left_mps",
        "hand_left_nm",
        "motor_right_nm",
    ):
        assert name in header
    assert len(rows) == 1 + 500
    assert float(rows[2][0]) == pytest.approx(0.001)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["simulate", "--scenario", "no_such_place"], "no_such_place"),
        (["simulate", "--rider", "nobody"], "nobody"),
        (["simulate", "--set", "chair.mass_kg=10"], "chair.mass_kg"),
        (["simulate", "--set", "chair.mass_kg=nan"], "chair.mass_kg"),
        (["simulate", "--set", "chair.wings=2"], "chair.wings"),
        (["simulate", "--set", "oops"], "NAME=VALUE"),
        (["simulate", "--duration", "-3"], "--duration"),
        (["simulate", "--rate", "50"], "control.rate_hz"),
        (["bench", "dashboard", "--busy", "99"], "--busy = 99 is out of range"),
        (["bench", "dashboard", "--busy", "-1"], "--busy = -1 is out of range"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert err.count("\n") == 1
    assert "Traceback" not in err


def test_malformed_scenario_file_names_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps(
            {
                "terrain": {
                    "kind": "track",
                    "width_m": 2.0,
                    "segments": [{"length_m": 5, "grade_pct": 40}],
                },
            }
        )
    )
    assert main(["simulate", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "grade_pct" in err and "25" in err
    broken = tmp_path / "broken.json"
    broken.write_text('{"title": "x",\n "terrain": ')
    assert main(["simulate", "--scenario", str(broken)]) == 2
    assert "line" in capsys.readouterr().err


def test_catalogues_list_the_builtins(capsys: pytest.CaptureFixture[str]) -> None:
    scenarios = run_json(capsys, ["scenarios", "--json"])
    assert isinstance(scenarios, list)
    names = {s["name"] for s in scenarios}
    assert {
        "flat_corridor",
        "ramp_1in12",
        "cross_slope_2pct",
        "carpet_room",
        "mixed_course",
        "spin_on_spot",
    } <= names
    ramp = next(s for s in scenarios if s["name"] == "ramp_1in12")
    assert ramp["max_grade_pct"] == pytest.approx(100 / 12, abs=0.05)
    riders = run_json(capsys, ["riders", "--json"])
    assert isinstance(riders, list)
    assert {"steady", "spin", "descent_braking"} <= {r["name"] for r in riders}
    params = run_json(capsys, ["params", "--json"])
    assert isinstance(params, list)
    mass = next(p for p in params if p["name"] == "chair.mass_kg")
    assert mass["min"] == 18.0 and mass["unit"] == "kg"


def test_calibrate_identifies_the_perturbed_rig(capsys: pytest.CaptureFixture[str]) -> None:
    out = run_json(capsys, ["calibrate", "--seed", "5", "--json"])
    assert isinstance(out, dict)
    for side in ("left", "right"):
        truth = out["sim_rig_truth"][side]["mass_kg"]
        assert out[side]["mass_kg"] == pytest.approx(truth, rel=0.02)
        assert out[side]["mass_std_kg"] > 0.0


def test_bench_fidelity_one_row_per_combination(capsys: pytest.CaptureFixture[str]) -> None:
    rows = run_json(
        capsys,
        ["bench", "fidelity", "--scenario", "flat_corridor", "--duration", "2", "--json"],
    )
    assert isinstance(rows, list)
    assert len(rows) == 4  # 2 modes × 2 controllers
    assert {(r["mode"], r["controller"]) for r in rows} == {
        ("admittance", "lqr"),
        ("admittance", "pid"),
        ("paper", "lqr"),
        ("paper", "pid"),
    }
    for r in rows:
        assert set(r) >= {
            "scenario",
            "mode",
            "controller",
            "rms_speed_error_pct",
            "end_position_error_m",
            "realtime_factor",
        }


def test_bench_fidelity_seeds_reports_the_worst_seed(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "fidelity", "--scenario", "flat_corridor", "--duration", "2"]
    argv += ["--mode", "admittance", "--controller", "lqr", "--json"]
    rows = run_json(capsys, [*argv, "--seeds", "0-2"])
    assert isinstance(rows, list) and len(rows) == 1
    row = rows[0]
    assert row["seeds"] == "0-2" and row["worst_seed"] in (0, 1, 2)
    # The worst over seeds 0-2 includes seed 0, the --seed default: never below it.
    assert row["worst_rms_speed_error_pct"] >= row["rms_speed_error_pct"]
    # And it is the figure a plain run at that seed gives.
    again = run_json(capsys, [*argv, "--seed", str(row["worst_seed"])])
    assert isinstance(again, list)
    assert again[0]["rms_speed_error_pct"] == row["worst_rms_speed_error_pct"]


@pytest.mark.parametrize("bad", ["3", "5-2", "a-b", "0-100"])
def test_bench_fidelity_refuses_a_bad_seed_range(bad: str) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["bench", "fidelity", "--seeds", bad])
    assert exc.value.code == 2
