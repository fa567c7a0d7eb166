"""Configuration of the simulated roller rig, and the physics of the rig it implies.

The simulated rig is configured by its own frozen :class:`SimRigConfig` (``drivers`` may not
import ``engine``), whose defaults are the nominal WheelSims rig with a 24-inch wheel. This
module also owns the rig's rim-equivalent inertia: it is computed here on purpose and not
shared with ``engine.params``, so that a slip in one physics code path cannot hide in the
other. :func:`perturbed_truth` draws the seeded "real" rig that differs from the nominal one
as a patient's own wheels and a worn bearing would.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from drivers.sim.actuators import SimActuatorConfig

# Bounds of the seeded perturbation of the true plant around the nominal configuration.
MASS_FACTOR_RANGE = (0.85, 1.15)
"""Each side's rim-equivalent inertia is scaled by a factor uniform in this range."""
FRICTION_FACTOR_RANGE = (0.5, 2.0)
"""Each side's Coulomb and viscous friction are scaled by factors log-uniform in this range."""

_POSITIVE = (
    "wheel_radius_m",
    "roller_radius_m",
    "motor_to_roller_ratio",
    "motor_torque_limit_nm",
    "encoder_counts_per_rev",
    "substep_s",
)
_NON_NEGATIVE = (
    "wheel_inertia_kgm2",
    "roller_inertia_kgm2",
    "motor_inertia_kgm2",
    "motor_lag_s",
    "bearing_friction_n",
    "viscous_friction_nspm",
    "encoder_noise_counts",
    "torque_ripple_frac",
)


@dataclass(frozen=True)
class SimRigConfig:
    """Nominal physical rig, per side (both sides are built alike) [SI units]."""

    wheel_radius_m: float = 0.305
    wheel_inertia_kgm2: float = 0.10
    roller_radius_m: float = 0.088
    roller_inertia_kgm2: float = 0.025
    motor_inertia_kgm2: float = 4e-4
    motor_to_roller_ratio: float = 4.0
    """N = motor speed / roller speed."""
    motor_torque_limit_nm: float = 8.0
    motor_lag_s: float = 0.002
    """Time constant of the motor torque's first-order lag (0 = none)."""
    encoder_counts_per_rev: float = 65536.0
    """Counts per roller revolution."""
    bearing_friction_n: float = 2.0
    """Coulomb friction at the rim per side (nominal)."""
    viscous_friction_nspm: float = 0.6
    """Viscous friction at the rim per side (nominal)."""
    encoder_noise_counts: float = 0.3
    """σ of the Gaussian jitter added to the position before quantisation [counts]."""
    torque_ripple_frac: float = 0.002
    """σ of the noise on the produced torque, as a fraction of the torque limit."""
    seed: int = 0
    perturb: bool = True
    """Draw the true plant around the nominal values (see :func:`perturbed_truth`)."""
    substep_s: float = 0.001
    """Largest integration step; 1 ms is exact for the drive and lag, see the tests."""
    actuators: SimActuatorConfig = field(default_factory=SimActuatorConfig)
    """The platform's actuators (``count=0``: a rig without a platform)."""

    def __post_init__(self) -> None:
        for name in _POSITIVE + _NON_NEGATIVE:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"sim.{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"sim.{name} must be finite, got {value!r}")
            if name in _POSITIVE and value <= 0.0:
                raise ValueError(f"sim.{name} must be positive, got {value!r}")
            if value < 0.0:
                raise ValueError(f"sim.{name} must not be negative, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"sim.seed must be an int, got {self.seed!r}")
        if not isinstance(self.perturb, bool):
            raise ValueError(f"sim.perturb must be a bool, got {self.perturb!r}")
        if self.substep_s > 0.01:
            raise ValueError(f"sim.substep_s = {self.substep_s:g} s is too coarse (≤ 0.01 s)")
        if not isinstance(self.actuators, SimActuatorConfig):
            raise ValueError(f"sim.actuators must be a SimActuatorConfig, got {self.actuators!r}")
        if rim_mass_kg(self) <= 0.0:
            raise ValueError("sim: the rim-equivalent inertia must be positive")

    def replace(self, **changes: object) -> SimRigConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


def rim_mass_kg(config: SimRigConfig) -> float:
    """Nominal rim-equivalent inertia of wheel + roller + motor [kg].

    m = I_w/r_w² + (I_r + N² I_m)/r_roller²: the wheel turns at v/r_w, the roller at
    v/r_roller and the motor N times faster than the roller.
    """
    wheel = config.wheel_inertia_kgm2 / config.wheel_radius_m**2
    roller_side = config.roller_inertia_kgm2 + config.motor_to_roller_ratio**2 * (
        config.motor_inertia_kgm2
    )
    return wheel + roller_side / config.roller_radius_m**2


@dataclass(frozen=True)
class SideTruth:
    """The true plant of one side, for tests and diagnostics only."""

    mass_kg: float
    coulomb_n: float
    viscous_nspm: float


@dataclass(frozen=True)
class RigTruth:
    """The true plant of both sides."""

    left: SideTruth
    right: SideTruth


def perturbed_truth(config: SimRigConfig) -> RigTruth:
    """The seeded true plant: nominal values, or with ``perturb`` scaled per side.

    Mass factors are uniform in :data:`MASS_FACTOR_RANGE`; Coulomb and viscous friction
    factors are independent and log-uniform in :data:`FRICTION_FACTOR_RANGE`.
    """
    m = rim_mass_kg(config)
    fc, b = config.bearing_friction_n, config.viscous_friction_nspm
    if not config.perturb:
        side = SideTruth(m, fc, b)
        return RigTruth(side, side)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 1]))
    lo, hi = FRICTION_FACTOR_RANGE
    sides = []
    for _ in range(2):
        mass_factor = float(rng.uniform(*MASS_FACTOR_RANGE))
        fc_factor, b_factor = (float(x) for x in np.exp(rng.uniform(np.log(lo), np.log(hi), 2)))
        sides.append(SideTruth(m * mass_factor, fc * fc_factor, b * b_factor))
    return RigTruth(sides[0], sides[1])
