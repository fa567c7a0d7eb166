"""Renderer tests: observer convergence, coasting, fidelity bound, gains, anti-windup."""

from __future__ import annotations

import math

import numpy as np

from app.simulation import sim_rig_config, simulate
from drivers.sim import SimRigDriver
from engine.chair import ChairState, VirtualChair
from engine.control_design import design_force_observer, design_speed_lqr, design_speed_pid
from engine.haptics import HapticRenderer
from engine.observer import RimForceObserver, RimModel
from engine.params import G_MPS2, SimParams
from engine.rider_profile import load_rider
from engine.scenario import load_scenario
from engine.speed_control import LqrSpeedController, PidSpeedController


class _Flat:
    def __init__(self, crr: float = 0.01) -> None:
        self.crr = crr

    def sample(self, x_m: float, y_m: float) -> tuple[float, float, float, float]:
        return 0.0, 0.0, self.crr, 1.0


def _truth_rims(driver: SimRigDriver) -> tuple[RimModel, RimModel]:
    t = driver.truth
    return (
        RimModel(t.left.mass_kg, t.left.coulomb_n, t.left.viscous_nspm),
        RimModel(t.right.mass_kg, t.right.coulomb_n, t.right.viscous_nspm),
    )


def test_observer_converges_to_constant_hand_force() -> None:
    params = SimParams()
    driver = SimRigDriver(sim_rig_config(params, seed=3))
    rims = _truth_rims(driver)
    renderer = HapticRenderer(params, _Flat(), *rims)
    renderer.reset(ChairState(), driver.read(0.0))
    hand_n = 20.0
    dt = renderer.dt_s
    left: list[float] = []
    right: list[float] = []
    for k in range(1, 2000):
        driver.apply_hand_torque_nm(hand_n * params.chair.wheel_radius_m, 0.0)
        driver.write(renderer.update(driver.read(k * dt)))
        left.append(renderer.obs_left.hand_force_n)
        right.append(renderer.obs_right.hand_force_n)
    # Mean over the last 0.5 s (per-tick noise ≈ 0.8 N from ripple and encoder jitter).
    assert abs(float(np.mean(left[-500:])) - hand_n) < 0.5
    assert abs(float(np.mean(right[-500:]))) < 0.5
    assert renderer.obs_left.speed_mps > 0.2  # the rendered chair does move


def test_coasting_decelerates_at_rolling_resistance() -> None:
    params = SimParams()
    crr = 0.02
    chair = VirtualChair(params.chair, _Flat(crr))
    chair.reset(ChairState(speed_mps=1.0))
    for _ in range(500):
        chair.step(1e-3, 0.0, 0.0)
    assert math.isclose((1.0 - chair.speed_mps) / 0.5, crr * G_MPS2, rel_tol=1e-3)


def test_flat_corridor_fidelity_bound() -> None:
    scenario = load_scenario("flat_corridor")
    res = simulate(SimParams(), scenario, load_rider(scenario.default_rider), 6.0)
    assert res.fidelity.rms_speed_error_pct < 0.5
    assert res.fidelity.end_position_error_m < 0.05


def test_gains_finite_and_stable() -> None:
    params = SimParams()
    dt = params.control.period_s
    lag = params.rig.motor_lag_s
    lqr = design_speed_lqr(5.8, lag, dt, params.control.speed_bandwidth_hz)
    assert all(math.isfinite(x) for x in (lqr.k_int, lqr.k_err, lqr.k_force))
    assert all(abs(p) < 1.0 for p in lqr.closed_loop_poles)
    pid = design_speed_pid(5.8, lag, dt, params.control.speed_bandwidth_hz)
    assert pid.phase_margin_deg >= 50.0 and pid.kp > 0.0 and pid.ki > 0.0
    obs = design_force_observer(5.8, dt, params.control.observer_bandwidth_hz)
    assert obs.stable and len(obs.poles) == 4
    assert all(math.isfinite(x) for x in (obs.l_pos, obs.l_vel, obs.l_force, obs.l_rate))


def test_integrator_does_not_wind_up_while_saturated() -> None:
    dt = 1e-3
    gains = design_speed_lqr(5.8, 0.002, dt, 25.0)
    pid = PidSpeedController(design_speed_pid(5.8, 0.002, dt, 25.0), dt)
    lqr = LqrSpeedController(gains, dt, 0.002)
    for ctrl in (pid, lqr):
        for _ in range(2000):
            u = ctrl.update(5.0, 0.0, 10.0)  # a huge error the limit cannot correct
        assert u == 10.0 and ctrl.saturated
        assert abs(ctrl.integral) < 1e-9


def test_observer_estimate_is_unbiased_on_noise_free_model() -> None:
    model = RimModel(5.0, 1.0, 0.5)
    dt = 1e-3
    obs = RimForceObserver(model, design_force_observer(5.0, dt, 40.0), dt)
    obs.reset(0.0)
    p = v = 0.0
    for _ in range(2000):  # exact plant: constant 10 N hand, zero motor
        f = 10.0 - model.friction_n(v)
        p += v * dt + 0.5 * dt * dt * f / model.mass_kg
        v += dt * f / model.mass_kg
        obs.update(p, 0.0)
    assert abs(obs.hand_force_n - 10.0) < 0.05
    assert abs(obs.speed_mps - v) < 1e-3
    assert np.isfinite(obs.hand_force_rate_nps)


def test_pid_renderer_runs() -> None:
    from engine.params import with_overrides

    params = with_overrides(SimParams(), {"control.controller": "pid"})
    scenario = load_scenario("flat_corridor")
    res = simulate(params, scenario, load_rider(scenario.default_rider), 3.0)
    assert res.fidelity.rms_speed_error_pct < 1.0


def _hand_impulse_errors() -> tuple[float, float, float]:
    """A known push on the sim rig (one 0.45 s, 100 N half-sine on the left rim per
    second, 4 s): max |∫(F̄ − F) dt| [N·s] of the impulse force, max |∫(F̄ − F) dt −
    m̂ (v̂ − v)| (the momentum identity's residual) [N·s], and F̄'s per-tick RMS error [N]."""
    params = SimParams()
    driver = SimRigDriver(sim_rig_config(params, seed=5))
    renderer = HapticRenderer(params, _Flat(), *_truth_rims(driver))
    renderer.reset(ChairState(), driver.read(0.0))
    dt = renderer.dt_s
    r_w = params.chair.wheel_radius_m
    obs = renderer.obs_left
    mass = obs.model.mass_kg
    err = worst = worst_residual = sq = 0.0
    f_prev = 0.0
    n = 4000
    for k in range(1, n):
        t = k * dt
        driver.write(renderer.update(driver.read(t)))
        # The estimate at tick k is of the force held over the period before it.
        err += (obs.impulse_force_n - f_prev) * dt
        sq += (obs.impulse_force_n - f_prev) ** 2
        worst = max(worst, abs(err))
        residual = err - mass * (obs.speed_mps - driver.wheel_speed_mps[0])
        worst_residual = max(worst_residual, abs(residual))
        phase = t % 1.0
        f_prev = 100.0 * math.sin(math.pi * phase / 0.45) if phase < 0.45 else 0.0
        driver.apply_hand_torque_nm(f_prev * r_w, 0.0)
    return worst, worst_residual, math.sqrt(sq / n)


def test_impulse_force_integral_matches_hand_impulse() -> None:
    """The momentum identity: ∫F̄ dt − ∫F dt = m̂ (v̂ − v) + (friction-model error), so of
    4 pushes of 28.6 N·s each the virtual chair misses only a bounded few mN·s (the
    filtered force's integral misses about twice as much here, and drifts on long runs)."""
    worst, worst_residual, rms_n = _hand_impulse_errors()
    assert worst_residual < 0.012  # ≈ 8 mN·s lost once, through zero speed at the start
    assert worst < 0.035  # plus the transient m̂ (v̂ − v) at push onsets
    assert rms_n < 10.0  # per-tick noise, low-passed by the 90 kg virtual chair


class _StaleEvery:
    """The sim rig, but every ``n``-th reading is the previous one again (same seq), as
    the serial driver reports when a STATE frame was lost or late. The plant still runs."""

    def __init__(self, inner: SimRigDriver, n: int) -> None:
        self.inner = inner
        self.n = n
        self.k = 0
        self.last: object = None

    def read(self, t_s: float):  # type: ignore[no-untyped-def]
        fresh = self.inner.read(t_s)
        self.k += 1
        if self.last is not None and self.k % self.n == 0:
            return self.last
        self.last = fresh
        return fresh

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)


def _stale_run(n: int | None, name: str = "flat_corridor") -> tuple[float, int]:
    """Fidelity of 20 s of ``name`` with every n-th reading stale (None: none), and how
    many ticks the renderer saw stale."""
    scenario = load_scenario(name)
    link = None if n is None else (lambda plant: _StaleEvery(plant, n))
    res = simulate(SimParams(), scenario, load_rider(scenario.default_rider), 20.0, link=link)  # type: ignore[arg-type]
    return res.fidelity.rms_speed_error_pct, res.stale_samples


def test_a_stale_reading_is_bridged_by_the_model_not_taken_as_a_stopped_rim() -> None:
    """A lost frame must not read as the rim stopping dead: with one reading in five stale
    (the serial link over a pty re-read 10–15 % of STATEs here), the observer predicts
    through it and the flat corridor renders at 0.14 % against 0.08 % with none stale;
    taking the old position (and drive torque) as a new measurement rendered it at 73 %
    (measured on this run before the change: a force spike every fifth tick)."""
    clean, none_stale = _stale_run(None)
    lossy, stale = _stale_run(5)
    assert none_stale == 0
    assert stale == 20_000 // 5
    assert lossy < 0.5
    assert lossy < 2.0 * clean + 0.1


def test_observer_compares_a_sample_with_the_estimate_at_its_own_time() -> None:
    """A rim at a constant 1 m/s (the motor balancing friction exactly), sampled 0.6 ms
    before each tick but every 7th time 0.0 ms (a serial board's own STATE, taken later
    than usual): told each sample's age, the observer's estimate stays exact; taken as of
    the tick, the 0.6 mm timing step reads as a speed step of centimetres per second."""
    model = RimModel(5.0, 1.0, 0.5)
    dt, v = 1e-3, 1.0
    gains = design_force_observer(5.0, dt, 40.0)
    told = RimForceObserver(model, gains, dt)
    blind = RimForceObserver(model, gains, dt)
    told.reset(0.0, v)
    blind.reset(0.0, v)
    worst_told = worst_blind = 0.0
    for k in range(1, 500):
        age = 0.0 if k % 7 == 0 else 6e-4
        p = v * (k * dt - age)  # the rim's position at the sample's own time
        told.update(p, model.friction_n(v), age)
        blind.update(p, model.friction_n(v))
        worst_told = max(worst_told, abs(told.speed_mps - v), abs(told.hand_force_n) * 1e-3)
        worst_blind = max(worst_blind, abs(blind.speed_mps - v))
    assert worst_told < 1e-9
    assert worst_blind > 0.05


class _SampledLate:
    """The sim rig read as a serial board samples it: 0.6 ms before the tick, but every
    7th reading at the tick itself. ``honest``: the reading says when it was taken (as
    the serial driver does); otherwise it claims the tick's time."""

    def __init__(self, inner: SimRigDriver, honest: bool) -> None:
        self.inner = inner
        self.honest = honest
        self.k = 0

    def read(self, t_s: float):  # type: ignore[no-untyped-def]
        self.k += 1
        at = t_s if self.k % 7 == 0 else t_s - 6e-4
        sensors = self.inner.read(at)
        return sensors if self.honest else sensors._replace(t_s=t_s)

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)


def test_samples_taken_off_the_tick_render_as_well_as_on_it() -> None:
    """The whole renderer on the flat corridor (20 s, the default rider) with its readings
    taken off the tick as above: told their times, it renders within a little of the
    on-the-tick run; claimed at the tick, the same readings render several times worse
    (the check can fail)."""
    scenario = load_scenario("flat_corridor")

    def run(link: object) -> float:
        res = simulate(SimParams(), scenario, load_rider(scenario.default_rider), 20.0, link=link)  # type: ignore[arg-type]
        return res.fidelity.rms_speed_error_pct

    clean = run(None)
    told = run(lambda plant: _SampledLate(plant, honest=True))
    blind = run(lambda plant: _SampledLate(plant, honest=False))
    assert told < 2.0 * clean + 0.1
    assert blind > 3.0 * told
