"""The simulated physical roller rig: two wheel-roller-motor trains, their encoders and drives.

Per side the wheel, roller, chain and motor turn together without slip, so each side is one
rim-equivalent mass driven at the rim by the user's hand torque and the motor, against
Coulomb and viscous bearing friction::

    m·v̇ = τ_hand/r_w + τ_m·N/r_roller − F_c·tanh(v/0.005) − b·v

The motor torque is a first-order lag of the clamped command plus seeded ripple; the encoder
quantises the roller angle after seeded jitter. The integration is built to be exact where it
can be (drive force and lag are integrated in closed form over each substep, positions by the
trapezoid rule) and L-stable where friction is stiff (the Coulomb term is linearised
implicitly), so the default 1 ms substep is one step per tick of a 1 kHz loop. The hot path
uses Python floats only and pre-drawn noise, because the whole headless tick has ~10 µs.
The platform's actuators (:mod:`drivers.sim.actuators`) move with the same clock; while the
e-stop is pressed their drives are unpowered and they hold.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.base import RigCommand, RigSensors
from drivers.sim.actuators import SimActuators
from drivers.sim.config import RigTruth, SimRigConfig, perturbed_truth

_COULOMB_SMOOTHING_MPS = 0.005
"""Speed scale of the tanh that smooths Coulomb friction through zero."""
_NOISE_BLOCK = 8192
_new_record = tuple.__new__


class SimRigDriver:
    """A :class:`drivers.base.RigDriver` (and ``HandTorqueInput``) backed by the plant model.

    ``read(t_s)`` advances the plant from its previous time to ``t_s`` with the last written
    command and the last applied hand torques (the first call only sets the clock), then
    returns the sensors. Nothing here allocates per tick beyond the returned record.
    """

    name = "sim"
    simulated_time = True
    """The plant's time is whatever ``read(t)`` is given: it stands still while its host
    process does (see :attr:`drivers.base.RigDriver`)."""

    def __init__(self, config: SimRigConfig | None = None) -> None:
        cfg = SimRigConfig() if config is None else config
        self.config = cfg
        self.truth: RigTruth = perturbed_truth(cfg)
        """True per-side plant (tests and diagnostics only; the engine must calibrate)."""
        self.estop_pressed = False
        """Hardware e-stop input; while pressed the drives produce no torque."""
        self.fault = ""
        self._seq = 0
        self.rejected_commands = 0
        """Commands with a non-finite set-point (treated as zero on that side)."""
        self.closed = False
        self.actuators = SimActuators(cfg.actuators, cfg.seed)
        """The platform's actuators (their truth and fault injection: tests only)."""

        self._limit_nm = float(cfg.motor_torque_limit_nm)
        self._force_per_torque = cfg.motor_to_roller_ratio / cfg.roller_radius_m
        self._inv_wheel_radius = 1.0 / cfg.wheel_radius_m
        self._counts_per_m = cfg.encoder_counts_per_rev / (2.0 * math.pi * cfg.roller_radius_m)
        self._enc_sigma = float(cfg.encoder_noise_counts)
        self._ripple_nm = cfg.torque_ripple_frac * cfg.motor_torque_limit_nm
        self._lag_s = float(cfg.motor_lag_s)
        self._substep_s = float(cfg.substep_s)
        self._inv_substep = 1.0 / cfg.substep_s
        left, right = self.truth.left, self.truth.right

        self._rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 2]))
        self._noise: list[float] = []
        self._noise_i = 0
        self._refill_noise()

        self._t_s: float | None = None
        self._cmd_l = 0.0
        self._cmd_r = 0.0
        self._hand_l_n = 0.0
        self._hand_r_n = 0.0
        # Produced (lagged, ripple-free) torques [N·m], rim speeds [m/s], rim positions [m].
        self._state = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._out_l = 0.0  # last produced torque including ripple [N·m]
        self._out_r = 0.0
        eps_inv = 1.0 / _COULOMB_SMOOTHING_MPS
        self._side_consts = (
            left.mass_kg,
            right.mass_kg,
            left.coulomb_n * eps_inv,
            right.coulomb_n * eps_inv,
            left.coulomb_n,
            right.coulomb_n,
            0.5 * left.viscous_nspm,
            0.5 * right.viscous_nspm,
        )
        self._step_consts = (0.0, 0.0, self._force_per_torque, self._ripple_nm, eps_inv)
        self._dt = -1.0
        self._set_step(self._substep_s)

    # ----------------------------------------------------------------- internals
    def _refill_noise(self) -> None:
        self._noise = self._rng.standard_normal(_NOISE_BLOCK).tolist()
        self._noise_i = 0

    def _set_step(self, dt: float) -> None:
        """Closed-form lag coefficients for a substep of ``dt`` [s]."""
        self._dt = dt
        decay = mean_frac = 0.0
        if self._lag_s > 0.0:
            decay = math.exp(-dt / self._lag_s)
            # Mean over the step of the lag's transient, as a fraction of its start value.
            mean_frac = self._lag_s * (1.0 - decay) / dt
        _, _, g, rip, eps_inv = self._step_consts
        self._step_consts = (decay, mean_frac, g, rip, eps_inv)

    def _advance(self, span_s: float) -> None:
        """Integrate both sides over ``span_s`` [s] in equal substeps ≤ ``substep_s``."""
        n = math.ceil(span_s * self._inv_substep - 1e-9)
        n = max(n, 1)
        dt = span_s / n
        if abs(dt - self._dt) > 1e-12:
            self._set_step(dt)
        decay, mean_frac, g, rip, eps_inv = self._step_consts
        m_l, m_r, kc_l, kc_r, fc_l, fc_r, hb_l, hb_r = self._side_consts
        if self.estop_pressed:
            tgt_l = tgt_r = 0.0
        else:
            tgt_l, tgt_r = self._cmd_l, self._cmd_r
        hand_l, hand_r = self._hand_l_n, self._hand_r_n
        tau_l, tau_r, v_l, v_r, p_l, p_r = self._state
        noise, i = self._noise, self._noise_i
        rip_l = rip_r = 0.0
        tanh = math.tanh
        for _ in range(n):
            if i + 2 > _NOISE_BLOCK:
                self._refill_noise()
                noise, i = self._noise, 0
            rip_l = noise[i] * rip
            rip_r = noise[i + 1] * rip
            i += 2
            # Mean drive torque over the step in closed form (exact for the lag), then the
            # friction implicitly: Coulomb linearised backward Euler, viscous trapezoidal.
            d = tau_l - tgt_l
            force = (tgt_l + d * mean_frac + rip_l) * g + hand_l
            tau_l = tgt_l + d * decay
            th = tanh(v_l * eps_inv)
            k = kc_l * (1.0 - th * th)
            v_new = (m_l * v_l + dt * (force - fc_l * th + (k - hb_l) * v_l)) / (
                m_l + dt * (k + hb_l)
            )
            p_l += 0.5 * dt * (v_l + v_new)
            v_l = v_new
            d = tau_r - tgt_r
            force = (tgt_r + d * mean_frac + rip_r) * g + hand_r
            tau_r = tgt_r + d * decay
            th = tanh(v_r * eps_inv)
            k = kc_r * (1.0 - th * th)
            v_new = (m_r * v_r + dt * (force - fc_r * th + (k - hb_r) * v_r)) / (
                m_r + dt * (k + hb_r)
            )
            p_r += 0.5 * dt * (v_r + v_new)
            v_r = v_new
        self._noise_i = i
        self._state = (tau_l, tau_r, v_l, v_r, p_l, p_r)
        self._out_l = tau_l + rip_l
        self._out_r = tau_r + rip_r

    # ---------------------------------------------------------------- RigDriver
    def read(self, t_s: float) -> RigSensors:
        """Advance the plant to ``t_s`` [s] and return the sensors (first call sets the clock)."""
        last = self._t_s
        if last is None:
            if not math.isfinite(t_s):
                raise ValueError(f"read time must be finite, got {t_s!r}")
            self._t_s = t_s
        elif t_s > last:
            if t_s == math.inf:
                raise ValueError("read time must be finite")
            self._advance(t_s - last)
            self.actuators.advance(t_s - last, self.estop_pressed)
            self._t_s = t_s
        i = self._noise_i
        if i + 2 > _NOISE_BLOCK:
            self._refill_noise()
            i = 0
        noise, sigma, cpm = self._noise, self._enc_sigma, self._counts_per_m
        self._noise_i = i + 2
        state = self._state
        self._seq += 1
        act = self.actuators
        positions, limit_flags, zero_flags = act.sense() if act.n else ((), 0, 0)
        # tuple.__new__ skips the NamedTuple's Python-level __new__: 0.13 µs instead of 0.7.
        return _new_record(
            RigSensors,
            (
                t_s,
                math.floor(state[4] * cpm + noise[i] * sigma),
                math.floor(state[5] * cpm + noise[i + 1] * sigma),
                self._out_l,
                self._out_r,
                self.estop_pressed,
                self.fault,
                positions,
                limit_flags,
                zero_flags,
                self._seq,
            ),
        )

    def write(self, command: RigCommand) -> None:
        """Store the set-points, clamped to ±limit; a non-finite one counts as rejected → 0.

        Actuator set-points (encoder frame, clamped to the stroke) go to the actuators;
        ``()`` holds them; a wrong count or a non-finite one holds them and is counted in
        ``actuators.rejected``.
        """
        left = command[0]
        right = command[1]
        if self.actuators.n:
            self.actuators.command(command[2])
        lim = self._limit_nm
        if not (-math.inf < left < math.inf and -math.inf < right < math.inf):
            self.rejected_commands += 1
            if not math.isfinite(left):
                left = 0.0
            if not math.isfinite(right):
                right = 0.0
        self._cmd_l = lim if left > lim else (-lim if left < -lim else float(left))
        self._cmd_r = lim if right > lim else (-lim if right < -lim else float(right))

    def safe_stop(self) -> None:
        """Zero the set-points and the drives' torque at once (the bridge is disabled);
        the actuators hold where they are."""
        self._cmd_l = self._cmd_r = 0.0
        self.actuators.hold()
        _, _, v_l, v_r, p_l, p_r = self._state
        self._state = (0.0, 0.0, v_l, v_r, p_l, p_r)
        self._out_l = self._out_r = 0.0

    def close(self) -> None:
        """Leave the motors at zero torque; the plant may still be read."""
        self.safe_stop()
        self.closed = True

    # ---------------------------------------------------- the simulated human
    def apply_hand_torque_nm(self, left_nm: float, right_nm: float) -> None:
        """Hand-rim torques [N·m] held until the next call; non-finite → 0."""
        inv_r = self._inv_wheel_radius
        self._hand_l_n = left_nm * inv_r if math.isfinite(left_nm) else 0.0
        self._hand_r_n = right_nm * inv_r if math.isfinite(right_nm) else 0.0

    # ------------------------------------------------------------ ground truth
    @property
    def wheel_speed_mps(self) -> tuple[float, float]:
        """True rim speeds (left, right) [m/s]: what the user feels."""
        return (self._state[2], self._state[3])

    @property
    def rim_position_m(self) -> tuple[float, float]:
        """True rim travel (left, right) [m] since the start."""
        return (self._state[4], self._state[5])

    @property
    def motor_torque_nm(self) -> tuple[float, float]:
        """Torque the motors produce now, ripple included [N·m]."""
        return (self._out_l, self._out_r)

    @property
    def time_s(self) -> float | None:
        """The plant's clock [s] (None before the first read)."""
        return self._t_s
