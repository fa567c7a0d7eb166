"""Rider profiles: the validated, file-backed description of a virtual rider.

A :class:`RiderProfile` says how a scripted person in the chair pushes (cycle frequency,
contact time, peak hand-rim torque, left/right asymmetry), what speed they aim for, whether
they brake on descents, how they steer along the route and when they start and stop. It is
data only: :mod:`engine.rider` turns it into torques. Profiles load from JSON files shaped
like scenarios (one object, one key per field, unknown keys rejected); the built-in ones live
in ``engine/riders/*.json``. Every numeric field carries its unit, range and one line of
documentation in its metadata, so a profile that exists is one that is physically
meaningful, and every error a user can cause is one line naming the field
(see ``docs/rider-format.md``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from engine.json_input import read_json_file
from engine.params import check_number
from engine.params import ranged as _p

RIDERS_DIR = Path(__file__).with_name("riders")

RiderMode = Literal["propel", "spin"]
_MODES = ("propel", "spin")


class RiderError(ValueError):
    """A rider profile that cannot be used; the one-line message names the field or file."""


def _flag(default: bool, doc: str) -> Any:
    return field(default=default, metadata={"unit": "", "kind": "bool", "doc": doc})


def _text(default: str, doc: str) -> Any:
    return field(default=default, metadata={"unit": "", "kind": "str", "doc": doc})


@dataclass(frozen=True)
class RiderProfile:
    """How a virtual rider pushes, brakes and steers (all torques at the hand rim, per side)."""

    name: str = _text("custom", "short identifier, e.g. 'steady'")
    description: str = _text("", "one line for people")
    mode: RiderMode = field(
        default="propel",
        metadata={
            "unit": "",
            "kind": "str",
            "doc": "propel (follow the route) | spin (on the spot)",
        },
    )
    push_frequency_hz: float = _p(1.0, "Hz", 0.3, 2.0, "push cycles per second (typical 0.9-1.1)")
    push_duration_s: float = _p(
        0.45, "s", 0.15, 1.0, "hand contact time per cycle; shorter than the cycle 1/f"
    )
    peak_torque_nm: float = _p(
        35.0, "N·m", 5.0, 120.0, "strongest side's full-effort peak torque (typical 25-45)"
    )
    asymmetry: float = _p(
        0.0, "1", -0.5, 0.5, "right/left peak ratio - 1; -0.25 is a right side 25 % weaker"
    )
    target_speed_mps: float = _p(
        1.1, "m/s", 0.0, 3.0, "self-selected speed aimed for (typical 1.0-1.3); rim speed in spin"
    )
    speed_gain_per_mps: float = _p(
        4.0, "1/(m/s)", 0.1, 50.0, "fraction of full effort per m/s of speed deficit, capped at 1"
    )
    brake_on_descent: bool = _flag(False, "brake with the hands on descents when too fast")
    brake_margin_mps: float = _p(
        0.1, "m/s", 0.0, 1.0, "speed above target at which descent braking starts"
    )
    brake_gain_nm_per_mps: float = _p(
        40.0, "N·m/(m/s)", 0.0, 200.0, "hand friction torque per side per m/s above target"
    )
    max_brake_torque_nm: float = _p(
        15.0, "N·m", 1.0, 60.0, "largest hand friction torque per side (braking, steering, stop)"
    )
    brake_smoothing_s: float = _p(
        0.15, "s", 0.02, 2.0, "first-order time constant with which hand friction builds and fades"
    )
    steer: bool = _flag(True, "follow the scenario route (pure pursuit)")
    steer_gain_per_rad: float = _p(
        1.0, "1/rad", 0.0, 10.0, "push torque split (right +, left -) per rad of heading error"
    )
    steer_damping_s: float = _p(
        0.8, "s", 0.0, 5.0, "yaw-rate anticipation: the split acts on error - damping·yaw rate"
    )
    steer_trim_time_s: float = _p(
        4.0, "s", 0.5, 100.0, "integral time of the learned split that cancels a steady pull"
    )
    steer_drag_nm_per_rad: float = _p(
        10.0, "N·m/rad", 0.0, 60.0, "one-sided drag on the inner rim, per rad of error over 0.2"
    )
    lookahead_m: float = _p(1.5, "m", 0.3, 10.0, "pure-pursuit lookahead distance along the route")
    round_trips: bool = _flag(
        False, "at the route's end turn round and ride it back, again and again (demos)"
    )
    jitter_frac: float = _p(
        0.0, "1", 0.0, 0.3, "seeded cycle-to-cycle spread (1 sigma) of peak, period, contact"
    )
    max_hand_speed_mps: float = _p(
        4.0, "m/s", 1.0, 10.0, "rim speed at which a push can no longer add force (Hill)"
    )
    start_delay_s: float = _p(0.0, "s", 0.0, 600.0, "hands off until this time")
    stop_after_s: float | None = _p(
        None, "s", 0.1, 36000.0, "optional: stop (brake to rest, then hands off) at this time"
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            meta = f.metadata
            kind = meta.get("kind")
            if kind == "bool":
                if not isinstance(value, bool):
                    raise RiderError(f"{f.name} must be true or false, got {value!r}")
            elif kind == "str":
                if not isinstance(value, str):
                    raise RiderError(f"{f.name} must be a string, got {value!r}")
            elif value is not None or f.default is not None:
                object.__setattr__(self, f.name, _number(f.name, value, meta))
        if not self.name or len(self.name) > 64:
            raise RiderError(f"name must be 1 to 64 characters, got {self.name!r}")
        if self.mode not in _MODES:
            raise RiderError(f"mode must be 'propel' or 'spin', got {self.mode!r}")
        period_s = 1.0 / self.push_frequency_hz
        if self.push_duration_s >= period_s:
            raise RiderError(
                f"push_duration_s = {self.push_duration_s:g} is out of range: must be shorter "
                f"than the push cycle 1/push_frequency_hz = {period_s:.3g} s"
            )
        if self.stop_after_s is not None and self.stop_after_s <= self.start_delay_s:
            raise RiderError(
                f"stop_after_s = {self.stop_after_s:g} is out of range: must be later than "
                f"start_delay_s = {self.start_delay_s:g} s"
            )

    @property
    def side_peaks_nm(self) -> tuple[float, float]:
        """Full-effort (left, right) peak torques [N·m]; the stronger side has the peak."""
        ratio = 1.0 + self.asymmetry
        if ratio < 1.0:
            return self.peak_torque_nm, self.peak_torque_nm * ratio
        return self.peak_torque_nm / ratio, self.peak_torque_nm


def _number(name: str, value: object, meta: Any) -> float:
    return check_number(name, value, meta, RiderError)


_FIELD_NAMES = tuple(f.name for f in dataclasses.fields(RiderProfile))


def profile_from_dict(doc: object, source: str = "rider") -> RiderProfile:
    """Build a profile from a parsed JSON object; errors are one line prefixed by ``source``."""
    if not isinstance(doc, dict):
        raise RiderError(f"{source}: a rider file must hold one JSON object, got {doc!r:.40}")
    unknown = sorted(set(doc) - set(_FIELD_NAMES))
    if unknown:
        raise RiderError(
            f"{source}: unknown field {unknown[0]!r}; allowed fields: {', '.join(_FIELD_NAMES)}"
        )
    try:
        return RiderProfile(**doc)
    except RiderError as exc:
        raise RiderError(f"{source}: {exc}") from None


def builtin_rider_names() -> list[str]:
    """Names of the profiles shipped in ``engine/riders``, sorted."""
    return sorted(p.stem for p in RIDERS_DIR.glob("*.json"))


def load_rider(name_or_path: str | Path) -> RiderProfile:
    """Load a built-in profile by name (``"steady"``) or a profile file by path.

    A missing ``name`` in the file defaults to the file's stem.
    """
    text_ref = str(name_or_path)
    if isinstance(name_or_path, Path) or text_ref.endswith(".json") or "/" in text_ref:
        path = Path(name_or_path)
    else:
        path = RIDERS_DIR / f"{text_ref}.json"
        if not path.is_file():
            names = ", ".join(builtin_rider_names())
            raise RiderError(f"unknown rider {text_ref!r}; built-in riders: {names}")
    if not path.is_file():
        raise RiderError(f"cannot read rider file {str(path)!r}: no such file")
    doc = read_json_file(path, RiderError, where=path.name)
    if isinstance(doc, dict) and "name" not in doc:
        doc = {"name": path.stem, **doc}
    return profile_from_dict(doc, path.name)


def profile_to_dict(profile: RiderProfile) -> dict[str, Any]:
    """Plain JSON-ready dict of a profile (round-trips through :func:`profile_from_dict`)."""
    return dataclasses.asdict(profile)


def list_riders() -> list[dict[str, Any]]:
    """One summary row per built-in profile, for the CLI table and ``--json``."""
    rows: list[dict[str, Any]] = []
    for name in builtin_rider_names():
        p = load_rider(name)
        rows.append(
            {
                "name": p.name,
                "description": p.description,
                "mode": p.mode,
                "push_frequency_hz": p.push_frequency_hz,
                "peak_torque_nm": p.peak_torque_nm,
                "asymmetry": p.asymmetry,
                "target_speed_mps": p.target_speed_mps,
                "brake_on_descent": p.brake_on_descent,
            }
        )
    return rows


def describe_rider_fields() -> list[dict[str, Any]]:
    """One row per profile field: name, default, unit, range, doc (for docs and the CLI)."""
    return [
        {
            "name": f.name,
            "default": f.default,
            "unit": f.metadata.get("unit", ""),
            "min": f.metadata.get("min"),
            "max": f.metadata.get("max"),
            "doc": f.metadata.get("doc", ""),
        }
        for f in dataclasses.fields(RiderProfile)
    ]
