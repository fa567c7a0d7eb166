"""argparse types for numbers: plain decimal ASCII only.

Python's ``float`` and ``int`` also take ``٨٠`` (Arabic-Indic digits), ``8_0`` and, for
``float``, ``inf`` and ``nan``; a clinician's typo must not become a parameter.
"""

from __future__ import annotations

import argparse
import re

from engine.params import parse_decimal

_INTEGER = re.compile(r"[+-]?[0-9]+")


def decimal_float(text: str) -> float:
    value = parse_decimal(text)
    if value is None:
        raise argparse.ArgumentTypeError(f"not a plain decimal number: {text!r}")
    return value


def decimal_int(text: str) -> int:
    if not _INTEGER.fullmatch(text.strip()):
        raise argparse.ArgumentTypeError(f"not a plain whole number: {text!r}")
    return int(text)
