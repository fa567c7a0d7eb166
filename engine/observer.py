"""Per-side estimation of rim speed and the user's hand-rim force, with no force sensor.

The admittance renderer needs the force the user puts on each rim. It is inferred from the
encoder position and the motor force the engine commanded: a current estimator on the state
(p, v, F_hand) of the rim model m v̇ = F_hand + F_motor − F_friction, whose gains come from
:func:`engine.control_design.design_force_observer`. ``m`` and the friction are each
side's *calibrated* values (:mod:`engine.calibration`), never the sim plant's truth.

Besides the filtered force, each update yields ``impulse_force_n``: the mean hand force over
the period just ended that the rim model needs to explain the *estimated* momentum change,
F̄ = m̂ (v̂_k − v̂_{k−1})/dt − F̄_motor + f̂(v̂_{k−1}), i.e. the model's force plus the share of
the innovation the filter put into the speed. Summed over ticks it telescopes:
Σ F̄ dt = m̂ (v̂_N − v̂_0) − ∫F_motor dt + ∫f̂ dt, so its integral (the hand impulse) is exact
to within m̂ times the bounded speed-estimate error, whatever the filter's lag — a lag
only delays momentum, never loses it. The filtered force alone lacks the velocity
corrections, and its integral wanders by tens of mN·s. The renderer drives the virtual
chair with the impulse force and keeps the smooth filtered force for the feedforward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from engine.control_design import ObserverGains

# Smoothing of sgn(v) in the rig friction model; matches the calibration's regression.
FRICTION_SMOOTHING_MPS = 0.005


@dataclass(frozen=True)
class RimModel:
    """One side's rim-equivalent inertia and friction, as identified by calibration."""

    mass_kg: float
    coulomb_n: float
    viscous_nspm: float

    def friction_n(self, speed_mps: float) -> float:
        return (
            self.coulomb_n * math.tanh(speed_mps / FRICTION_SMOOTHING_MPS)
            + self.viscous_nspm * speed_mps
        )


class RimForceObserver:
    """Current estimator of (p, v, F_hand) for one side; real-time safe."""

    def __init__(self, model: RimModel, gains: ObserverGains, dt_s: float) -> None:
        self.model = model
        self._dt = dt_s
        self._inv_m = 1.0 / model.mass_kg
        self._l_pos = gains.l_pos
        self._l_vel = gains.l_vel
        self._l_force = gains.l_force
        self._l_rate = gains.l_rate
        self._c_pr = dt_s**3 / (6.0 * model.mass_kg)  # position per unit Ḟ over a period
        self._c_vr = dt_s**2 / (2.0 * model.mass_kg)  # speed per unit Ḟ over a period
        self._coulomb = model.coulomb_n
        self._viscous = model.viscous_nspm
        self.position_m = 0.0
        self.speed_mps = 0.0
        self.hand_force_n = 0.0
        self.hand_force_rate_nps = 0.0
        self.impulse_force_n = 0.0
        self._m_l_vel_dt = model.mass_kg * gains.l_vel / dt_s  # speed correction as force

    def reset(self, position_m: float, speed_mps: float = 0.0) -> None:
        self.position_m = position_m
        self.speed_mps = speed_mps
        self.hand_force_n = 0.0
        self.hand_force_rate_nps = 0.0
        self.impulse_force_n = 0.0

    def update(
        self, measured_position_m: float, motor_force_n: float, sample_age_s: float = 0.0
    ) -> None:
        """Predict over the last period with the motor force that acted, then correct.

        ``motor_force_n`` is the mean rim force of the motor over the last period [N]. After
        the update ``hand_force_n`` estimates the hand force at the end of the period and
        ``hand_force_rate_nps`` its slope; ``impulse_force_n`` is the momentum-consistent
        mean hand force over the period (module docstring): the predicted ramp's mean
        f + ḟ dt/2 plus m̂ l_v ν/dt, the speed correction expressed as a force.

        ``sample_age_s``: how long before the end of the period the position was sampled
        (a serial board samples when a COMMAND arrives or on its own clock, not on the
        host's tick). The measurement is compared with the estimate at its own time,
        p̂ − v̂·age: taken as of the tick, a sample 0.95 then 1.1 ms apart reads as a speed
        step of ±15 % (seen over the board emulator; docs/serial-protocol.md). 0 on the
        simulated rig, whose samples are the tick's: the update is then bit for bit the
        plain one.
        """
        self.predict(motor_force_n)
        innovation = measured_position_m - (self.position_m - self.speed_mps * sample_age_s)
        self.position_m += self._l_pos * innovation
        self.speed_mps += self._l_vel * innovation
        self.hand_force_n += self._l_force * innovation
        self.hand_force_rate_nps += self._l_rate * innovation
        self.impulse_force_n += self._m_l_vel_dt * innovation

    def predict(self, motor_force_n: float) -> None:
        """Advance the estimate over one period by the model alone (:meth:`update` without
        its correction). Alone, for a period with no new encoder reading (the rig's sample
        is stale: a lost or late frame): taking the old position as a measurement instead
        would read as the rim stopping dead, then jumping — a force spike the virtual chair
        and the user feel."""
        dt = self._dt
        v = self.speed_mps
        f = self.hand_force_n
        rate = self.hand_force_rate_nps
        friction = self._coulomb * math.tanh(v / FRICTION_SMOOTHING_MPS) + self._viscous * v
        acc = (f + motor_force_n - friction) * self._inv_m
        # Summed left to right from the old position, as the rounding always was.
        self.position_m = self.position_m + dt * v + 0.5 * dt * dt * acc + self._c_pr * rate
        self.speed_mps = v + dt * acc + self._c_vr * rate
        self.hand_force_n = f + dt * rate
        self.impulse_force_n = f + 0.5 * dt * rate

    @property
    def accel_mps2(self) -> float:
        """Estimated rim acceleration without the motor: F_hand/m − friction (for paper mode)."""
        return (self.hand_force_n - self.model.friction_n(self.speed_mps)) * self._inv_m
