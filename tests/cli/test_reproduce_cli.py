"""``wheelsim reproduce`` as a user meets it: one JSON object, PNG figures, one-line errors.

The command is built with its own ``add_parser`` so that these tests do not depend on its
registration in :mod:`app.cli.main`; the one test that goes through ``main`` is skipped
while ``reproduce`` is not registered there.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from app.cli import reproduce_cmd
from app.cli.errors import UsageError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="wheelsim")
    reproduce_cmd.add_parser(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def test_json_rows_files_and_parameters(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "new" / "figures"  # created, parents included
    args = parse(["reproduce", "--out", str(out_dir), "--json", "--seed", "1"])
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"rows", "files", "parameters"}
    rows = out["rows"]
    assert [(r["controller"], r["test"]) for r in rows] == [
        (c, f"{kind}_{v}") for c in ("pid", "lqr") for kind in ("step", "ramp")
        for v in ("0.5", "0.7", "1.0")
    ]  # fmt: skip
    for row in rows:
        assert set(row) == {
            "controller",
            "test",
            "rise_time_s",
            "overshoot_pct",
            "settling_time_s",
            "steady_state_error_mps",
            "tracking_rms_mps",
            "roller_torque_rms_nm",
        }
        speed = float(row["test"].split("_")[1])
        assert row["settling_time_s"] is not None  # null would mean never settled
        assert abs(row["steady_state_error_mps"]) < 0.01 * speed
    names = sorted(Path(f).name for f in out["files"])
    assert names == ["ramp_responses.png", "roller_torque.png", "step_responses.png"]
    for f in out["files"]:
        assert Path(f).parent == out_dir
        assert Path(f).read_bytes()[:8] == PNG_MAGIC
    params = out["parameters"]
    assert params["seed"] == 1
    assert params["control"]["rate_hz"] == 1000.0
    assert set(params["controller_gains"]) == {"pid_left", "pid_right", "lqr_left", "lqr_right"}
    assert params["calibration"]["left"]["mass_kg"] > 0.0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--rate", "50"], "--rate: control.rate_hz = 50 is out of range"),
        (["--seed", "-1"], "--seed must be 0 or more"),
    ],
)
def test_bad_arguments_are_usage_errors(tmp_path: Path, argv: list[str], message: str) -> None:
    args = parse(["reproduce", "--out", str(tmp_path), *argv])
    with pytest.raises(UsageError, match=message.replace("(", r"\(")) as exc:
        args.func(args)
    assert "\n" not in str(exc.value)


def test_a_rate_that_is_not_a_plain_number_is_refused_by_the_parser(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        parse(["reproduce", "--out", str(tmp_path), "--rate", "nan"])
    assert exc.value.code == 2
    assert "--rate: not a plain decimal number: 'nan'" in capsys.readouterr().err


def test_out_that_is_a_file_is_a_usage_error(tmp_path: Path) -> None:
    target = tmp_path / "taken"
    target.write_text("not a directory")
    args = parse(["reproduce", "--out", str(target)])
    with pytest.raises(UsageError, match="exists and is not a directory"):
        args.func(args)


def test_main_maps_errors_to_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main as cli_main

    if reproduce_cmd not in cli_main.COMMANDS:
        pytest.skip("'reproduce' is not registered in app.cli.main.COMMANDS yet")
    assert cli_main.main(["reproduce", "--out", str(tmp_path), "--rate", "50"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("wheelsim reproduce: --rate:")
    assert err.count("\n") == 1


def test_table_for_people(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = parse(["reproduce", "--out", str(tmp_path), "--rate", "500"])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "500 Hz" in text
    for heading in ("rise [s]", "settle [s]", "ss error [m/s]", "torque rms [N·m]"):
        assert heading in text  # the brackets survive rich's markup
    assert "ramp_1.0" in text
    assert "roller_torque.png" in text
