"""Haptic rendering on the rollers: make each wheel feel the virtual chair (DESIGN §4).

Two schemes share the observer, the virtual chair and the speed controllers:

- ``admittance`` (default): the user's rim force on each side is estimated from the encoder
  and the commanded motor force (:mod:`engine.observer`), integrated through the virtual
  chair of :mod:`engine.chair`, and each roller tracks its virtual wheel's speed with a
  stiff speed loop plus the feedforward force that the rig's own (calibrated) inertia and
  friction need: F_motor = m̂ a_virtual − F̂_hand + f̂(w) + feedback. The virtual chair is
  driven by the observer's momentum-consistent force (its integral, the hand impulse, is
  exact up to a bounded term; see :mod:`engine.observer`), not by the filtered force:
  on terrain every lost mN·s becomes a position offset that gravity amplifies.
- ``paper``: the seed paper's set-point switching. While a roller speeds up (the user
  pushes), its set-point is its own measured speed and the motor only cancels rig
  friction; while it slows, the set-point is the model's coasting speed (slope, rolling
  and turning resistance).

Each tick is ``update(sensors) -> RigCommand``; nothing in it allocates, designs gains or
does I/O. Gains are designed in ``__init__`` with python-control.
"""

from __future__ import annotations

import math

from drivers.base import RigCommand, RigSensors
from engine.chair import ChairState, TerrainSampler, VirtualChair, body_rates
from engine.control_design import LqrGains, PidGains, RendererDesign, design_renderer
from engine.observer import RimForceObserver, RimModel
from engine.params import SimParams
from engine.speed_control import LqrSpeedController, PidSpeedController, SpeedController

MAX_SAMPLE_AGE_S = 0.01
"""A fresh rig sample more than this off the tick (either way; a board that stalled, then
sent) is not compared with the estimate but bridged by the model like a stale one: the
shift p̂ − v̂·age leaves out ½·a·age², 25 µm at 0.5 m/s² and 10 ms (ten periods; half the
serial link timeout), and grows with the square of the age."""

_new_command = tuple.__new__  # skips the NamedTuple's Python-level __new__ in the loop
# Defaults of any RigCommand fields after the two motor torques (e.g. platform set-points).
_COMMAND_TAIL: tuple[object, ...] = tuple(
    RigCommand._field_defaults[name] for name in RigCommand._fields[2:]
)


def paper_eq17_motor_torque_nm(
    chain_tension_n: float,
    motor_sprocket_m: float,
    roller_sprocket_m: float,
    motor_inertia_kgm2: float,
    roller_inertia_kgm2: float,
) -> float:
    """The paper's eq. 17–18: M_m = T_c (r_m + J_m r_r² / (J_r r_m)) [N·m].

    From M_m − T_c r_m = J_m α_m (14), T_c r_r = J_r α_r (15), α_r r_r = α_m r_m (16): the
    motor torque that produces chain tension T_c [N] while it also accelerates its own
    rotor. Units: N × (m + kg·m²·m²/(kg·m²·m)) = N·m, a torque. The live loop does not use
    it directly: there the rig's whole rim-equivalent inertia is identified by calibration
    and rendered as m̂·a, and the motor torque is the rim force through the static ratio
    τ = F r_roller / N.
    """
    return chain_tension_n * (
        motor_sprocket_m
        + motor_inertia_kgm2 * roller_sprocket_m**2 / (roller_inertia_kgm2 * motor_sprocket_m)
    )


def _lag_average_factor(lag_s: float, dt_s: float) -> float:
    """Mean over one period of a first-order lag's remaining deviation: (τ/dt)(1 − e^{−dt/τ})."""
    if lag_s <= 0.0:
        return 0.0
    return lag_s / dt_s * (1.0 - math.exp(-dt_s / lag_s))


class HapticRenderer:
    """The per-tick pipeline estimate → virtual chair → speed control → motor torques."""

    def __init__(
        self,
        params: SimParams,
        terrain: TerrainSampler,
        rim_left: RimModel,
        rim_right: RimModel,
        design: RendererDesign | None = None,
    ) -> None:
        """``design``: the observer's and controllers' gains for these rims, designed
        elsewhere (:func:`design_renderer`, the slow part: python-control); None designs
        them here."""
        self.params = params
        ctl = params.control
        rig = params.rig
        dt = ctl.period_s
        self.dt_s = dt
        self.mode = ctl.mode
        self.chair = VirtualChair(params.chair, terrain)
        self._step_m = rig.encoder_step_m
        self._force_per_torque = rig.rim_force_per_motor_torque_per_m
        self._limit_n = rig.rim_force_limit_n
        self._lag_avg = _lag_average_factor(rig.motor_lag_s, dt)
        self._lag_decay = math.exp(-dt / rig.motor_lag_s) if rig.motor_lag_s > 0.0 else 0.0
        self.rims = (rim_left, rim_right)
        if design is None:
            design = design_renderer(params, rim_left, rim_right)
        self.observer_gains = design.observer
        self.obs_left = RimForceObserver(rim_left, self.observer_gains, dt)
        self.obs_right = RimForceObserver(rim_right, self.observer_gains, dt)
        self.ctrl_left = self._make_controller(design.left)
        self.ctrl_right = self._make_controller(design.right)
        self._push_threshold = ctl.paper_push_threshold_mps2
        self._half_b = 0.5 * params.chair.track_width_m
        self._track = params.chair.track_width_m
        # Commanded rim forces of the last tick and the motor forces measured then [N].
        self._cmd_left_n = 0.0
        self._cmd_right_n = 0.0
        # Model of the produced (lagged, ripple-free) motor rim force at this tick [N].
        self._lagged_left_n = 0.0
        self._lagged_right_n = 0.0
        self.target_left_mps = 0.0
        self.target_right_mps = 0.0
        self._seq = -1  # the rig's sample counter at the last tick (stale when unchanged)
        self.stale_samples = 0
        self.pushing_left = False
        self.pushing_right = False

    def _make_controller(self, gains: LqrGains | PidGains) -> SpeedController:
        ctl = self.params.control
        if isinstance(gains, PidGains):
            return PidSpeedController(gains, ctl.period_s)
        return LqrSpeedController(gains, ctl.period_s, self.params.rig.motor_lag_s)

    def gains_dict(self) -> dict[str, object]:
        ctrl = self.ctrl_left
        gains = ctrl.gains if isinstance(ctrl, (PidSpeedController, LqrSpeedController)) else None
        return {
            "speed_controller_left": gains.to_dict() if gains else None,
            "speed_controller_right": (
                self.ctrl_right.gains.to_dict()
                if isinstance(self.ctrl_right, (PidSpeedController, LqrSpeedController))
                else None
            ),
            "observer": self.observer_gains.to_dict(),
        }

    def reset(self, start: ChairState, sensors: RigSensors) -> None:
        """Synchronise estimates and set-points with the rig at rest (or at its speed)."""
        self.chair.reset(start)
        left, right = start.speed_mps, start.speed_mps
        self.obs_left.reset(sensors.encoder_left_counts * self._step_m, left)
        self.obs_right.reset(sensors.encoder_right_counts * self._step_m, right)
        self.ctrl_left.reset()
        self.ctrl_right.reset()
        self._cmd_left_n = 0.0
        self._cmd_right_n = 0.0
        self._lagged_left_n = sensors.motor_left_torque_nm * self._force_per_torque
        self._lagged_right_n = sensors.motor_right_torque_nm * self._force_per_torque
        self.target_left_mps = left
        self.target_right_mps = right
        self._seq = sensors.seq

    def update(self, sensors: RigSensors, sample_age_s: float = 0.0) -> RigCommand:
        """One tick: returns the motor torques to hold until the next tick.

        ``sample_age_s``: the tick's time minus the sample's (``sensors.t_s``) [s]; 0 on the
        simulated rig, either sign over a serial link (its driver reports how much earlier
        or later than usual the board sampled). A fresh sample more than
        :data:`MAX_SAMPLE_AGE_S` off is bridged by the model like a stale one."""
        fpt = self._force_per_torque
        avg = self._lag_avg
        decay = self._lag_decay
        # Mean motor rim force over the last period: the command through the (nominal) lag,
        # from the modelled start of the period, plus whatever the drive reports beyond the
        # model at its end (ripple, model error): the reported torque is a measurement.
        cmd_l = self._cmd_left_n
        cmd_r = self._cmd_right_n
        d_l = self._lagged_left_n - cmd_l
        d_r = self._lagged_right_n - cmd_r
        end_l = cmd_l + d_l * decay
        end_r = cmd_r + d_r * decay
        f_left = cmd_l + d_l * avg
        f_right = cmd_r + d_r * avg
        self._lagged_left_n = end_l
        self._lagged_right_n = end_r
        obs_l = self.obs_left
        obs_r = self.obs_right
        if sensors.seq != self._seq and -MAX_SAMPLE_AGE_S <= sample_age_s <= MAX_SAMPLE_AGE_S:
            f_left += sensors.motor_left_torque_nm * fpt - end_l
            f_right += sensors.motor_right_torque_nm * fpt - end_r
            obs_l.update(sensors.encoder_left_counts * self._step_m, f_left, sample_age_s)
            obs_r.update(sensors.encoder_right_counts * self._step_m, f_right, sample_age_s)
        else:  # no new reading this period (a lost or late frame): the model alone, for
            # the encoder and for the drive's reported torque (the old one is stale too)
            obs_l.predict(f_left)
            obs_r.predict(f_right)
            self.stale_samples += 1
        self._seq = sensors.seq
        if self.mode == "admittance":
            u_left, u_right = self._admittance(obs_l, obs_r)
        else:
            u_left, u_right = self._paper(obs_l, obs_r)
        self._cmd_left_n = u_left
        self._cmd_right_n = u_right
        return _new_command(RigCommand, (u_left / fpt, u_right / fpt, *_COMMAND_TAIL))

    def _admittance(self, obs_l: RimForceObserver, obs_r: RimForceObserver) -> tuple[float, float]:
        chair = self.chair
        f_hand_l = obs_l.hand_force_n
        f_hand_r = obs_r.hand_force_n
        # The impulse, not the filtered force: the chair's momentum must not drift.
        chair.step(self.dt_s, obs_l.impulse_force_n, obs_r.impulse_force_n)
        half = self._half_b * chair.yaw_rate_radps
        half_a = self._half_b * chair.yaw_accel_radps2
        w_l = chair.speed_mps - half
        w_r = chair.speed_mps + half
        rim_l, rim_r = self.rims
        ff_l = rim_l.mass_kg * (chair.accel_mps2 - half_a) - f_hand_l + rim_l.friction_n(w_l)
        ff_r = rim_r.mass_kg * (chair.accel_mps2 + half_a) - f_hand_r + rim_r.friction_n(w_r)
        self.target_left_mps = w_l
        self.target_right_mps = w_r
        limit = self._limit_n
        return (
            self.ctrl_left.update(w_l - obs_l.speed_mps, ff_l, limit),
            self.ctrl_right.update(w_r - obs_r.speed_mps, ff_r, limit),
        )

    def _paper(self, obs_l: RimForceObserver, obs_r: RimForceObserver) -> tuple[float, float]:
        chair = self.chair
        chair.step(self.dt_s, 0.0, 0.0)  # the model's coasting
        coast_l, coast_r = chair.wheel_speeds_mps()
        acc_l, acc_r = chair.wheel_accels_mps2()
        rim_l, rim_r = self.rims
        limit = self._limit_n
        thr = self._push_threshold
        v_l = obs_l.speed_mps
        v_r = obs_r.speed_mps
        push_l = obs_l.accel_mps2 * math.copysign(1.0, v_l) > thr
        push_r = obs_r.accel_mps2 * math.copysign(1.0, v_r) > thr
        if push_l:
            sp_l = v_l
            self.ctrl_left.reset()
            u_l = max(-limit, min(limit, rim_l.friction_n(v_l)))
        else:
            sp_l = coast_l
            ff = rim_l.mass_kg * acc_l + rim_l.friction_n(sp_l)
            u_l = self.ctrl_left.update(sp_l - v_l, ff, limit)
        if push_r:
            sp_r = v_r
            self.ctrl_right.reset()
            u_r = max(-limit, min(limit, rim_r.friction_n(v_r)))
        else:
            sp_r = coast_r
            ff = rim_r.mass_kg * acc_r + rim_r.friction_n(sp_r)
            u_r = self.ctrl_right.update(sp_r - v_r, ff, limit)
        # The coasting model continues from the speeds actually set.
        chair.speed_mps, chair.yaw_rate_radps = body_rates(sp_l, sp_r, self._track)
        self.target_left_mps = sp_l
        self.target_right_mps = sp_r
        self.pushing_left = push_l
        self.pushing_right = push_r
        return u_l, u_r
