"""Typed, validated parameters of the virtual chair, the rig and the control loop.

Every parameter is a field of a frozen dataclass whose metadata carries its unit, its
allowed range and one line of documentation. ``__post_init__`` validates each field, so a
parameter set that exists is a parameter set that is physically meaningful. The dotted
names (``chair.mass_kg``, ``rig.motor_lag_s`` …) are the names used by ``--set`` and by the
JSON output; :func:`describe_parameters` lists them for the docs and the CLI.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

G_MPS2 = 9.80665

# Stability floor for admittance-rendered wheelchairs (Chénier et al.): below these the
# rendered chair becomes unstable on real rigs, so the engine refuses to simulate them.
MIN_SIMULATED_MASS_KG = 18.0
MIN_SIMULATED_YAW_INERTIA_KGM2 = 1.0


class ParamError(ValueError):
    """A parameter value outside its documented range; the message names the field."""


def ranged(default: float | None, unit: str, lo: float, hi: float, doc: str) -> Any:
    """A dataclass field with its unit, allowed range and one line of documentation."""
    return field(default=default, metadata={"unit": unit, "min": lo, "max": hi, "doc": doc})


def check_number(
    name: str, value: object, meta: Mapping[str, Any], error: type[ValueError] = ParamError
) -> float:
    """``value`` as a float within ``meta``'s range, or ``error`` naming the field."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise error(f"{name} must be finite, got {value!r}")
    lo, hi = meta["min"], meta["max"]
    if not lo <= value <= hi:
        raise error(
            f"{name} = {value:g} is out of range: allowed {lo:g} to {hi:g} {meta['unit']}".rstrip()
        )
    return float(value)


def validate_ranges(obj: object, prefix: str, error: type[ValueError] = ParamError) -> None:
    """Check every :func:`ranged` field of the dataclass ``obj``."""
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        if "min" in f.metadata:
            check_number(f"{prefix}.{f.name}", getattr(obj, f.name), f.metadata, error)


_p = ranged


@dataclass(frozen=True)
class ChairParams:
    """The virtual wheelchair with its user, as one rigid body (DESIGN §3)."""

    mass_kg: float = _p(
        90.0, "kg", MIN_SIMULATED_MASS_KG, 400.0, "chair + user mass (stability floor 18 kg)"
    )
    yaw_inertia_kgm2: float = _p(
        7.5, "kg·m²", MIN_SIMULATED_YAW_INERTIA_KGM2, 60.0, "yaw inertia about the COM"
    )
    com_offset_m: float = _p(0.12, "m", 0.0, 0.6, "COM distance ahead of the rear axle")
    track_width_m: float = _p(0.56, "m", 0.3, 1.0, "distance between the drive wheels' contacts")
    wheel_radius_m: float = _p(0.305, "m", 0.15, 0.40, "drive wheel radius (24-inch wheel)")
    wheel_inertia_kgm2: float = _p(0.10, "kg·m²", 0.0, 1.0, "one drive wheel's spin inertia")
    turn_resistance_nm: float = _p(
        3.0, "N·m", 0.0, 100.0, "caster and tyre scrub moment resisting turning, M_turn"
    )

    def __post_init__(self) -> None:
        validate_ranges(self, "chair")

    @property
    def turning_inertia_kgm2(self) -> float:
        """Yaw inertia about the axle midpoint, I = J + m d²."""
        return self.yaw_inertia_kgm2 + self.mass_kg * self.com_offset_m**2


@dataclass(frozen=True)
class RigParams:
    """The roller rig: per side a wheel on a roller, chained to a motor (DESIGN §4)."""

    roller_radius_m: float = _p(0.088, "m", 0.02, 0.3, "roller radius (WheelSims rig)")
    roller_inertia_kgm2: float = _p(0.025, "kg·m²", 0.0, 1.0, "one roller's inertia")
    motor_inertia_kgm2: float = _p(4e-4, "kg·m²", 0.0, 0.05, "motor rotor inertia")
    motor_to_roller_ratio: float = _p(4.0, "1", 0.2, 50.0, "motor speed / roller speed, N")
    motor_torque_limit_nm: float = _p(8.0, "N·m", 0.1, 200.0, "motor torque limit")
    motor_lag_s: float = _p(0.002, "s", 0.0, 0.05, "motor torque first-order lag")
    encoder_counts_per_rev: float = _p(
        65536.0, "counts/rev", 64.0, 2.0**24, "roller encoder counts per roller revolution"
    )
    bearing_friction_n: float = _p(2.0, "N", 0.0, 50.0, "Coulomb friction at the rim per side")
    viscous_friction_nspm: float = _p(
        0.6, "N·s/m", 0.0, 50.0, "viscous friction at the rim per side"
    )

    def __post_init__(self) -> None:
        validate_ranges(self, "rig")

    @property
    def rim_force_per_motor_torque_per_m(self) -> float:
        """Rim force per motor torque [N per N·m]: the chain and roller as a static gearbox."""
        return self.motor_to_roller_ratio / self.roller_radius_m

    @property
    def rim_force_limit_n(self) -> float:
        """Largest rim force the motor can render [N]."""
        return self.motor_torque_limit_nm * self.rim_force_per_motor_torque_per_m

    def physical_mass_kg(self, chair: ChairParams) -> float:
        """Rim-equivalent inertia of wheel + roller + motor, m_phys (DESIGN §4)."""
        rw, rr, n = chair.wheel_radius_m, self.roller_radius_m, self.motor_to_roller_ratio
        return (
            chair.wheel_inertia_kgm2 / rw**2
            + (self.roller_inertia_kgm2 + n**2 * self.motor_inertia_kgm2) / rr**2
        )

    @property
    def encoder_step_m(self) -> float:
        """Rim travel per encoder count [m]."""
        return 2.0 * math.pi * self.roller_radius_m / self.encoder_counts_per_rev


Mode = Literal["admittance", "paper"]
ControllerKind = Literal["pid", "lqr"]


@dataclass(frozen=True)
class ControlParams:
    """Loop rate, rendering scheme, speed controller and estimator tuning."""

    mode: Mode = field(
        default="admittance",
        metadata={"unit": "", "doc": "haptic rendering scheme: admittance | paper"},
    )
    controller: ControllerKind = field(
        default="lqr", metadata={"unit": "", "doc": "roller speed controller: pid | lqr"}
    )
    rate_hz: float = _p(1000.0, "Hz", 100.0, 5000.0, "control loop rate")
    speed_bandwidth_hz: float = _p(
        25.0, "Hz", 1.0, 200.0, "closed-loop bandwidth of the roller speed controller"
    )
    observer_bandwidth_hz: float = _p(
        40.0, "Hz", 1.0, 400.0, "bandwidth of the rim-force Kalman filter (admittance mode)"
    )
    paper_push_threshold_mps2: float = _p(
        0.05, "m/s²", 0.0, 5.0, "paper mode: roller acceleration above which the user pushes"
    )

    def __post_init__(self) -> None:
        validate_ranges(self, "control")
        if self.mode not in ("admittance", "paper"):
            raise ParamError(f"control.mode must be 'admittance' or 'paper', got {self.mode!r}")
        if self.controller not in ("pid", "lqr"):
            raise ParamError(f"control.controller must be 'pid' or 'lqr', got {self.controller!r}")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class SimParams:
    """Everything a simulation needs besides the scenario and the rider."""

    chair: ChairParams = field(default_factory=ChairParams)
    rig: RigParams = field(default_factory=RigParams)
    control: ControlParams = field(default_factory=ControlParams)


T = TypeVar("T")


_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


def parse_decimal(raw: str) -> float | None:
    """``raw`` as a plain decimal number (ASCII digits, optional sign, point and exponent),
    else None. ``float`` alone also takes ``٨٠``, ``8_0``, ``inf`` and ``nan``."""
    text = raw.strip()
    if not _DECIMAL.fullmatch(text):
        return None
    value = float(text)
    return value if math.isfinite(value) else None


def _coerce(current: object, raw: str, name: str) -> object:
    if isinstance(current, str):
        return raw
    value = parse_decimal(raw)
    if value is None:
        raise ParamError(f"{name} must be a plain decimal number, got {raw!r}")
    return value


def with_overrides(params: SimParams, overrides: dict[str, str]) -> SimParams:
    """Apply ``--set group.name=value`` overrides; unknown names raise :class:`ParamError`."""
    groups: dict[str, Any] = {
        "chair": params.chair,
        "rig": params.rig,
        "control": params.control,
    }
    for name, raw in overrides.items():
        group, _, key = name.partition(".")
        if group not in groups or not key:
            raise ParamError(
                f"unknown parameter {name!r}: names start with chair., rig. or control."
            )
        obj = groups[group]
        names = {f.name for f in dataclasses.fields(obj)}
        if key not in names:
            raise ParamError(f"unknown parameter {name!r}; {group} has: {', '.join(sorted(names))}")
        value = _coerce(getattr(obj, key), raw, name)
        groups[group] = dataclasses.replace(obj, **{key: value})
    return SimParams(chair=groups["chair"], rig=groups["rig"], control=groups["control"])


def params_to_dict(params: SimParams) -> dict[str, dict[str, Any]]:
    """Plain JSON-ready dict of the parameters in effect."""
    return {
        "chair": dataclasses.asdict(params.chair),
        "rig": dataclasses.asdict(params.rig),
        "control": dataclasses.asdict(params.control),
    }


def describe_parameters() -> list[dict[str, Any]]:
    """One row per documented parameter: name, default, unit, range, doc."""
    rows: list[dict[str, Any]] = []
    for group, cls in (("chair", ChairParams), ("rig", RigParams), ("control", ControlParams)):
        for f in dataclasses.fields(cls):
            meta = f.metadata
            rows.append(
                {
                    "name": f"{group}.{f.name}",
                    "default": f.default,
                    "unit": meta.get("unit", ""),
                    "min": meta.get("min"),
                    "max": meta.get("max"),
                    "doc": meta.get("doc", ""),
                }
            )
    return rows
