"""Zero limit violations under random target sequences (hypothesis), on the sim rig.

The terrain under the chair and the chair's motion are drawn at random — slopes up to ±25°
along and across (far beyond the platform's ±9.5°), accelerations up to ±3 m/s², turns —
held for random spans from 10 ms (a step every tick or so) to 1.5 s. The whole pipeline
runs as in the loop (homed sim rig, encoders re-zeroed, targets → cueing → tracker →
inverse kinematics → the actuators → forward kinematics). Limits checked every tick, as
the safety layer would: tilt within ±10° (and the cueing's 9.5° plus a tracking margin),
the tilt rate over each 50 ms window within 3°/s, every actuator off its limit switches
and inside the usable stroke, set-points no faster than the actuators' speed limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.base import motor_command
from drivers.sim import SimRigConfig, SimRigDriver
from engine.platform import PlatformConfig, PlatformController, home_platform

D = math.radians
DT = 0.001
CFG = PlatformConfig()


class SteppedTerrain:
    """A plane whose gradient the test sets: sample() is the same everywhere."""

    def __init__(self) -> None:
        self.gx = 0.0
        self.gy = 0.0

    def sample(self, x_m: float, y_m: float) -> tuple[float, float, float, float]:
        return self.gx, self.gy, 0.01, 1.0


@dataclass
class Chair:
    x_m: float = 0.0
    y_m: float = 0.0
    heading_rad: float = 0.0
    speed_mps: float = 0.0
    accel_mps2: float = 0.0
    yaw_rate_radps: float = 0.0
    sin_pitch: float = 0.0
    sin_roll: float = 0.0


segment = st.tuples(
    st.floats(-D(25.0), D(25.0)),  # slope along the heading
    st.floats(-D(25.0), D(25.0)),  # slope across
    st.floats(-3.0, 3.0),  # acceleration [m/s²]
    st.floats(-2.0, 2.0),  # speed [m/s]
    st.floats(-1.5, 1.5),  # yaw rate [rad/s]
    st.floats(0.01, 1.5),  # how long it holds [s]
)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
@given(st.lists(segment, min_size=1, max_size=8), st.integers(0, 5))
def test_random_targets_never_break_a_limit(
    segments: list[tuple[float, float, float, float, float, float]], seed: int
) -> None:
    driver = SimRigDriver(SimRigConfig(seed=seed))
    platform = PlatformController(CFG, DT)
    t, _ = home_platform(driver, platform)
    terrain = SteppedTerrain()
    platform.begin_session(terrain)
    sensors = platform.correct(driver.read(t))
    platform.reset(sensors.actuator_positions_m)
    chair = Chair()
    act = CFG.actuator
    window_ticks = 50
    history: list[tuple[float, float]] = []
    violations: list[str] = []
    prev_sp: tuple[float, ...] | None = None
    for along, across, accel, speed, yaw_rate, hold_s in segments:
        terrain.gx, terrain.gy = math.tan(along), math.tan(across)
        # As the chair would sample it, facing east (engine.chair.attitude).
        f = math.sqrt(1.0 + terrain.gx**2)
        chair.sin_pitch = terrain.gx / f
        chair.sin_roll = terrain.gy / (math.sqrt(1.0 + terrain.gx**2 + terrain.gy**2) * f)
        chair.accel_mps2, chair.speed_mps, chair.yaw_rate_radps = accel, speed, yaw_rate
        for _ in range(max(1, round(hold_s / DT))):
            t += DT
            sensors = platform.correct(driver.read(t))
            pitch, roll = platform.measure(sensors.actuator_positions_m)
            setpoints = platform.update(chair)
            driver.write(motor_command(0.0, 0.0, platform.to_rig(setpoints)))
            history.append((pitch, roll))
            if max(abs(pitch), abs(roll)) > CFG.cueing.tilt_limit_rad + D(0.05):
                violations.append(f"tilt {math.degrees(pitch):.3f}°/{math.degrees(roll):.3f}°")
            if sensors.limit_flags:
                violations.append(f"limit switch {sensors.limit_flags:#b}")
            if not all(act.min_setpoint_m <= s <= act.max_setpoint_m for s in setpoints):
                violations.append(f"set-points {setpoints}")
            if prev_sp is not None:
                fastest = max(abs(a - b) for a, b in zip(setpoints, prev_sp, strict=True)) / DT
                if fastest > act.speed_limit_mps + 1e-9:
                    violations.append(f"set-point speed {fastest:.4f} m/s")
            prev_sp = setpoints
            if len(history) > window_ticks and len(history) % window_ticks == 0:
                (p0, r0), (p1, r1) = history[-1 - window_ticks], history[-1]
                rate = max(abs(p1 - p0), abs(r1 - r0)) / (window_ticks * DT)
                if rate > CFG.tilt_rate_limit_radps:
                    violations.append(f"tilt rate {math.degrees(rate):.3f}°/s")
    assert not violations, violations[:5]
    worst = max(max(abs(p), abs(r)) for p, r in history)
    assert worst < CFG.tilt_limit_rad  # the safety layer's 10°: never reached
