"""The motion platform (DESIGN §5; docs/platform.md): what tilts the patient's deck.

- :mod:`~engine.platform.kinematics`: the deck on its pivot, exact inverse kinematics,
  Newton forward kinematics; :mod:`~engine.platform.forward_solver`: the tick's warm one;
- :mod:`~engine.platform.targets`: the terrain's pitch and roll under the chair;
- :mod:`~engine.platform.cueing`: tilt coordination, rate and acceleration limits, clipping;
- :mod:`~engine.platform.tracker`: the paper's LQR (and a PID) on the actuator model;
- :mod:`~engine.platform.homing`: slow homing onto the zero sensors, re-zeroing;
- :mod:`~engine.platform.config`: every parameter, validated together;
- :mod:`~engine.platform.controller`: the pipeline the loops run each tick.
"""

from engine.platform.config import (
    ActuatorSpec,
    PlatformConfig,
    default_platform,
    rig_platform,
)
from engine.platform.controller import HomingOutcome, PlatformController, home_platform
from engine.platform.cueing import CueingParams, MotionCueing
from engine.platform.forward_solver import ForwardSolver
from engine.platform.homing import HomingParams, HomingRoutine, HomingStatus
from engine.platform.kinematics import (
    KinematicsError,
    PlatformGeometry,
    PlatformKinematics,
)
from engine.platform.targets import TargetParams, TerrainTargets
from engine.platform.tracker import TiltTracker, TrackerParams, make_tracker

__all__ = [
    "ActuatorSpec",
    "CueingParams",
    "ForwardSolver",
    "HomingOutcome",
    "HomingParams",
    "HomingRoutine",
    "HomingStatus",
    "KinematicsError",
    "MotionCueing",
    "PlatformConfig",
    "PlatformController",
    "PlatformGeometry",
    "PlatformKinematics",
    "TargetParams",
    "TerrainTargets",
    "TiltTracker",
    "TrackerParams",
    "default_platform",
    "home_platform",
    "make_tracker",
    "rig_platform",
]
