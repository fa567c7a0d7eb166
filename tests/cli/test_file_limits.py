"""Files and numbers from outside: bounded, and one line with exit 2 when refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.cli.main import main
from engine.json_input import MAX_DEPTH, MAX_FILE_BYTES, depth_of
from engine.params import parse_decimal


def test_depth_of_by_hand() -> None:
    assert depth_of(7) == 0
    assert depth_of([]) == 1
    assert depth_of({"a": [1, {"b": []}]}) == 4
    assert depth_of([[[[]]], []]) == 4


def _one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own refusals
        code = int(exc.code or 0)
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ('{"a":' * 5000 + "1" + "}" * 5000, "object"),
        ("[" * 100_000 + "]" * 100_000, "array"),
        ("[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1), "just too deep"),
    ],
)
@pytest.mark.parametrize("option", ["--scenario", "--rider"])
def test_deeply_nested_files_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, kind: str, option: str
) -> None:
    path = tmp_path / "deep.json"
    path.write_text(text)
    err = _one_line_exit_2(capsys, ["simulate", option, str(path), "--duration", "1"])
    assert f"nested more than {MAX_DEPTH} levels deep" in err, kind


@pytest.mark.parametrize("option", ["--scenario", "--rider"])
def test_a_file_over_the_size_limit_is_refused_unread(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str
) -> None:
    path = tmp_path / "big.json"
    path.write_text('{"pad": "' + "x" * MAX_FILE_BYTES + '"}')
    err = _one_line_exit_2(capsys, ["simulate", option, str(path), "--duration", "1"])
    assert f"larger than {MAX_FILE_BYTES} bytes" in err


@pytest.mark.parametrize("raw", ["٨٠", "8_0", "inf", "nan", "0x50", "80kg", "1e999", "1 2"])
def test_set_takes_plain_decimal_numbers_only(capsys: pytest.CaptureFixture[str], raw: str) -> None:
    assert parse_decimal(raw) is None
    err = _one_line_exit_2(capsys, ["simulate", "--set", f"chair.mass_kg={raw}"])
    assert "must be a plain decimal number" in err


@pytest.mark.parametrize(
    ("raw", "value"), [("80", 80.0), ("-1.5", -1.5), ("+.5", 0.5), ("8e1", 80.0), ("80.", 80.0)]
)
def test_plain_decimals_parse(raw: str, value: float) -> None:
    assert parse_decimal(raw) == value


@pytest.mark.parametrize("argv", [["simulate", "--duration", "٣"], ["simulate", "--rate", "1_000"]])
def test_options_take_plain_decimal_numbers_only(
    capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    assert "not a plain" in _one_line_exit_2(capsys, argv)
