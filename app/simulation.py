"""Assemble and run a headless simulation: sim rig + calibration + renderer + rider.

This is the one place that knows both the engine's nominal parameters and the sim rig's
configuration, so it lives in ``app`` (``engine`` never imports a concrete driver). The
sim rig gets the nominal values and perturbs them itself, seeded; the engine only ever
sees what calibration identified.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from drivers.native import status as native_status
from drivers.sim import SimActuatorConfig, SimRigConfig, SimRigDriver
from engine.calibration import CalibrationResult, run_calibration
from engine.chair import ChairState
from engine.haptics import HapticRenderer
from engine.headless import (
    Fidelity,
    Recording,
    Reference,
    SimulatedRig,
    fidelity,
    run_reference,
    run_rendered,
)
from engine.params import SimParams, params_to_dict
from engine.rider import VirtualRider
from engine.rider_profile import RiderProfile, profile_to_dict
from engine.scenario import Scenario


def sim_rig_config(params: SimParams, seed: int, platform: bool = True) -> SimRigConfig:
    """The sim rig built to the engine's nominal drawings; its plant perturbs them.
    ``platform=False``: a roller rig without the motion platform's actuators (the headless
    rendered loop never commands them, and sensing two idle drives costs ~1.5 µs a tick)."""
    rig = params.rig
    chair = params.chair
    return SimRigConfig(
        wheel_radius_m=chair.wheel_radius_m,
        wheel_inertia_kgm2=chair.wheel_inertia_kgm2,
        roller_radius_m=rig.roller_radius_m,
        roller_inertia_kgm2=rig.roller_inertia_kgm2,
        motor_inertia_kgm2=rig.motor_inertia_kgm2,
        motor_to_roller_ratio=rig.motor_to_roller_ratio,
        motor_torque_limit_nm=rig.motor_torque_limit_nm,
        motor_lag_s=rig.motor_lag_s,
        encoder_counts_per_rev=rig.encoder_counts_per_rev,
        bearing_friction_n=rig.bearing_friction_n,
        viscous_friction_nspm=rig.viscous_friction_nspm,
        seed=seed,
        actuators=SimActuatorConfig() if platform else SimActuatorConfig(count=0),
    )


def start_state(scenario: Scenario) -> ChairState:
    return ChairState(scenario.start_x_m, scenario.start_y_m, scenario.start_heading_rad)


@dataclass(frozen=True)
class SimulationResult:
    params: SimParams
    scenario: Scenario
    rider: RiderProfile
    seed: int
    calibration: CalibrationResult
    calibration_wall_s: float
    recording: Recording
    reference: Reference
    fidelity: Fidelity
    gains: dict[str, object]
    truth: dict[str, Any]
    stale_samples: int = 0
    """Rendered ticks whose rig reading was stale (unchanged seq): 0 on the sim rig."""

    @property
    def sim_s(self) -> float:
        return self.recording.ticks * self.params.control.period_s

    @property
    def realtime_factor(self) -> float:
        return self.sim_s / self.recording.wall_s if self.recording.wall_s > 0 else float("inf")

    @property
    def distance_m(self) -> float:
        """Distance travelled by the rendered chair along its path [m]."""
        import numpy as np

        x = self.recording["x_m"]
        y = self.recording["y_m"]
        return float(np.sum(np.hypot(np.diff(x), np.diff(y))))

    def summary(self) -> dict[str, Any]:
        rec = self.recording
        return {
            "scenario": self.scenario.name,
            "rider": self.rider.name,
            "mode": self.params.control.mode,
            "controller": self.params.control.controller,
            "rate_hz": self.params.control.rate_hz,
            "seed": self.seed,
            "ticks": rec.ticks,
            "sim_s": self.sim_s,
            "wall_s": rec.wall_s,
            "realtime_factor": self.realtime_factor,
            "compiled": native_status().active,
            "reference_wall_s": self.reference.wall_s,
            "calibration_wall_s": self.calibration_wall_s,
            "distance_m": self.distance_m,
            "end_x_m": float(rec["x_m"][-1]) if rec.ticks else 0.0,
            "end_y_m": float(rec["y_m"][-1]) if rec.ticks else 0.0,
            "mean_speed_mps": self.distance_m / self.sim_s if self.sim_s > 0 else 0.0,
            "fidelity": self.fidelity.to_dict(),
        }

    def to_dict(self) -> dict[str, Any]:
        out = self.summary()
        out["parameters"] = {
            **params_to_dict(self.params),
            "scenario": {"name": self.scenario.name, **self.scenario.source},
            "rider": profile_to_dict(self.rider),
            "controller_gains": self.gains,
        }
        out["calibration"] = self.calibration.to_dict()
        out["sim_rig_truth"] = self.truth
        return out


def simulate(
    params: SimParams,
    scenario: Scenario,
    rider: RiderProfile,
    duration_s: float,
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    reference_substeps: int = 10,
    link: Callable[[SimRigDriver], SimulatedRig] | None = None,
) -> SimulationResult:
    """Calibrate the sim rig, run the rendered loop with the rider, replay on the reference.

    ``link``: wraps the rendered run's rig (not the calibration's), e.g. a lossy link."""
    driver = SimRigDriver(sim_rig_config(params, seed, platform=False))
    t0 = time.perf_counter()
    cal = run_calibration(
        driver, params.rig, params.chair.wheel_radius_m, rate_hz=params.control.rate_hz
    )
    cal_wall = time.perf_counter() - t0
    # A fresh plant (same seed, same truth) at rest, as if the session starts after the sweep.
    driver = SimRigDriver(sim_rig_config(params, seed, platform=False))
    left, right = cal.rim_models()
    renderer = HapticRenderer(params, scenario.terrain, left, right)
    virtual_rider = VirtualRider(rider, scenario.route_xy_m, seed)
    start = start_state(scenario)
    rig = driver if link is None else link(driver)
    rec = run_rendered(renderer, rig, virtual_rider, start, duration_s, progress)
    ref = run_reference(
        params.chair,
        scenario.terrain,
        start,
        rec["t_s"],
        rec["hand_left_nm"],
        rec["hand_right_nm"],
        substeps=reference_substeps,
    )
    truth = driver.truth
    return SimulationResult(
        params=params,
        scenario=scenario,
        rider=rider,
        seed=seed,
        calibration=cal,
        calibration_wall_s=cal_wall,
        recording=rec,
        reference=ref,
        fidelity=fidelity(rec, ref),
        gains=renderer.gains_dict(),
        truth={"left": asdict(truth.left), "right": asdict(truth.right)},
        stale_samples=renderer.stale_samples,
    )
