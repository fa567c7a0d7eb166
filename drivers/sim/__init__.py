"""The simulated roller rig, the default driver: the physical plant with no hardware needed.

Re-exports the public surface: :class:`SimRigConfig` (the nominal rig), :class:`SimRigDriver`
(the plant behind the :class:`drivers.base.RigDriver` interface), the platform actuators'
:class:`SimActuatorConfig`, and the ground-truth types.
"""

from drivers.sim.actuators import SimActuatorConfig, SimActuators
from drivers.sim.config import (
    FRICTION_FACTOR_RANGE,
    MASS_FACTOR_RANGE,
    RigTruth,
    SideTruth,
    SimRigConfig,
    perturbed_truth,
    rim_mass_kg,
)
from drivers.sim.plant import SimRigDriver

__all__ = [
    "FRICTION_FACTOR_RANGE",
    "MASS_FACTOR_RANGE",
    "RigTruth",
    "SideTruth",
    "SimActuatorConfig",
    "SimActuators",
    "SimRigConfig",
    "SimRigDriver",
    "perturbed_truth",
    "rim_mass_kg",
]
