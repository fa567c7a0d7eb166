"""Start, talk to and stop the real-time engine process.

The app (or ``wheelsim engine`` standalone) creates the shared block, spawns the loop
process with the ``spawn`` start method (a clean interpreter: no inherited threads or
event loops), and then only reads telemetry/status and queues commands through the block.
The child builds the driver, the session and the supervisor, asks for real-time
scheduling, runs :class:`engine.live.loop.LiveLoop`, and reports its final figures on a
pipe when it exits. If the child dies, the board's watchdog (or the sim's absence of
commands) leaves the motors unpowered; the app sees the dead process and marks the session
interrupted.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import threading
import time
from dataclasses import asdict, dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

from app.heartbeat_agent import HUNG_TIMEOUT_S, start_agent
from engine.json_input import read_json_file
from engine.live.channel import Channel, EngineStatus, Reply


@dataclass(frozen=True)
class SessionSpec:
    """The scenario, rider and parameter overrides of a session (JSON-friendly)."""

    scenario: str = "mixed_course"
    rider: str | None = "steady"
    overrides: dict[str, str] = field(default_factory=dict)
    seed: int = 0


@dataclass(frozen=True)
class EngineConfig:
    rig: str = "sim"
    port: str | None = None
    rate_hz: float = 1000.0
    rt_priority: int = 80
    cpu: int | None = None
    telemetry_slots: int = 65536
    session: SessionSpec = field(default_factory=SessionSpec)
    max_seconds: float | None = None
    test_hooks: bool = False
    """Let the loop accept fault-injection commands (``test_stall``); benches and tests only."""
    hung_timeout_s: float = HUNG_TIMEOUT_S
    """The web side counts as hung, and its session is stopped, once its progress beat
    (:meth:`EngineHandle.beat`) is this old (:mod:`app.heartbeat_agent`)."""


RIG_DEFAULTS: dict[str, dict[str, str]] = {
    # A serial board adds about a tick of delay (a COMMAND acts from its arrival, the
    # STATE that shows it comes with the next one) plus the sample's age, ~0.8 ms. On the
    # sim rig with that much extra delay (2 ticks + 0.9 ms) the 40 Hz observer's loop
    # diverged and 1 tick + 0.9 ms rang; at 25 Hz it stays calm to 3 ticks + 0.9 ms.
    # Against the emulator at 40 Hz, about 1 serial session in 6–10 latched `instability`
    # within 0.15 s of its start. On the sim rig 25 Hz would cost fidelity (ramp_1in12
    # 0.61 % against 0.41 %): there it stays at 40 Hz. A session's own override wins.
    "serial": {"control.observer_bandwidth_hz": "25"},
}
"""Parameter defaults per rig, under the session's own overrides."""


def build_session(spec: SessionSpec, rate_hz: float, rig: str = "sim") -> Any:
    """Load scenario, rider and parameters; raises ValueError subclasses on bad input.
    ``rig``'s :data:`RIG_DEFAULTS` apply under the session's own overrides."""
    from engine.live.loop import LoopSession
    from engine.params import SimParams, with_overrides
    from engine.rider import VirtualRider
    from engine.rider_profile import load_rider
    from engine.scenario import load_scenario

    params = with_overrides(
        SimParams(),
        {**RIG_DEFAULTS.get(rig, {}), **spec.overrides, "control.rate_hz": repr(rate_hz)},
    )
    scenario = load_scenario(spec.scenario)
    rider = None
    if spec.rider:
        rider = VirtualRider(load_rider(spec.rider), scenario.route_xy_m, spec.seed)
    return LoopSession(params=params, scenario=scenario, rider=rider)


def _warm_up_sweep(session: Any, cfg: EngineConfig) -> Any:
    """A calibration sweep of a simulated rig, stepped as fast as it goes (~0.2 s): what
    the loop's warm-up design runs on before real time (LiveLoop.warm_up)."""
    from app.simulation import sim_rig_config
    from drivers import open_driver
    from engine.calibration import CalibrationSweep

    rig = open_driver("sim", config=sim_rig_config(session.params, cfg.session.seed))
    sweep = CalibrationSweep(session.params.rig, cfg.rate_hz)
    k = 0
    while not sweep.done:
        t_s = k / cfg.rate_hz
        k += 1
        rig.write(sweep.step(t_s, rig.read(t_s)))
    rig.close()
    return sweep.data()


def _open_rig(cfg: EngineConfig, session: Any) -> Any:
    from app.simulation import sim_rig_config
    from drivers import open_driver

    if cfg.rig == "sim":
        return open_driver("sim", config=sim_rig_config(session.params, cfg.session.seed))
    if cfg.rig == "serial":
        if not cfg.port:
            raise ValueError("the serial rig needs --port URL")
        return open_driver("serial", url=cfg.port)
    raise ValueError(f"unknown rig {cfg.rig!r}: sim or serial")


def load_session_file(path: str) -> SessionSpec:
    """A session file from the app: a JSON object with only SessionSpec's keys."""
    doc = read_json_file(Path(path), ValueError, where="session file")
    known = {"scenario", "rider", "overrides", "seed"}
    if not isinstance(doc, dict):
        raise ValueError("session file: a JSON object is expected")
    unknown = set(doc) - known
    if unknown:
        raise ValueError(f"session file: unknown keys {sorted(unknown)}; known {sorted(known)}")
    spec = SessionSpec(**doc)
    if not isinstance(spec.scenario, str) or not (
        spec.rider is None or isinstance(spec.rider, str)
    ):
        raise ValueError("session file: scenario and rider must be names or paths")
    if not isinstance(spec.seed, int) or not isinstance(spec.overrides, dict):
        raise ValueError("session file: seed must be an integer and overrides an object")
    return spec


def engine_main(cfg: EngineConfig, shm_name: str, conn: Connection, parent_pid: int = 0) -> None:
    """Entry point of the loop process."""
    from engine.live.design_process import DesignProcess
    from engine.live.loop import LiveLoop, make_supervisor, warm_up
    from engine.live.rtsched import enter_realtime, leave_realtime

    channel = Channel.attach(shm_name)
    driver = None
    designer = None
    try:
        session = build_session(cfg.session, cfg.rate_hz, cfg.rig)
        # Before the rig is opened: a serial board would sit unread meanwhile.
        designer = DesignProcess(cfg.cpu)  # before real time: an ordinary process
        warm_s = warm_up(session, _warm_up_sweep(session, cfg), designer)
        driver = _open_rig(cfg, session)
        actuators = len(driver.read(0.0).actuator_positions_m)
        supervisor = make_supervisor(session.params, 1.0 / cfg.rate_hz, actuators)

        def on_load(text: str) -> Any:
            return build_session(load_session_file(text), cfg.rate_hz, cfg.rig)

        loop = LiveLoop(
            driver,
            session,
            supervisor,
            channel,
            cfg.rate_hz,
            on_load=on_load,
            test_hooks=cfg.test_hooks,
            loop_cpu=cfg.cpu,
            designer=designer,
        )
        loop.parent_pid = parent_pid
        loop.job_wall_s["warm_up"] = warm_s
        # SIGTERM (EngineHandle.kill, systemd) ends the loop at the next tick through the
        # normal path: safe_stop below, final report to the parent. Only a flag is set here;
        # raising from a signal handler mid-tick could leave the driver half-written.
        signal.signal(signal.SIGTERM, lambda _sig, _frame: loop.request_stop("SIGTERM"))
        rt = enter_realtime(cfg.rt_priority, cfg.cpu)
        loop.rt_fifo = rt.sched_fifo
        loop.rt_locked = rt.memory_locked
        conn.send({"ready": True, "rt": rt.to_dict()})
        report = loop.run(cfg.max_seconds)
        leave_realtime()
        link = dict(getattr(driver, "stats", {}))  # the serial link's counters, if any
        done = {
            "done": True,
            "report": asdict(report),
            "rt": rt.to_dict(),
            "driver": link,
            "events": [list(e) for e in supervisor.events],  # transitions, faults' detail
        }
        conn.send(done | {"exit_reason": loop.exit_reason})
    except Exception as exc:  # reported to the parent, which shows it as one line
        # Bad input (an unknown scenario, a missing port) reads as its own message; anything
        # else is a bug and keeps its exception type.
        user_error = isinstance(exc, (ValueError, OSError))
        conn.send({"error": str(exc) if user_error else f"{exc.__class__.__name__}: {exc}"})
    finally:
        if driver is not None:
            driver.safe_stop()
            driver.close()
        if designer is not None:
            designer.close()
        channel.close()
        conn.close()


class EngineError(RuntimeError):
    """The engine process could not start, or died."""


class EngineHandle:
    """The app's side of the engine process."""

    def __init__(self, cfg: EngineConfig) -> None:
        self.cfg = cfg
        self.channel = Channel.create(cfg.telemetry_slots)
        ctx = mp.get_context("spawn")
        self._conn, child_conn = ctx.Pipe()
        self.process = ctx.Process(
            target=engine_main,
            args=(cfg, self.channel.name, child_conn, os.getpid()),
            daemon=True,
        )
        self.rt: dict[str, Any] = {}
        self.final: dict[str, Any] = {}
        self._send_lock = threading.Lock()
        self._reply_lock = threading.Lock()
        self._replies: dict[int, Reply] = {}
        self.agent: BaseProcess | None = None
        """The heartbeat agent (:mod:`app.heartbeat_agent`): it, not this process, beats
        the heartbeat the engine checks, while our progress beats are fresh."""

    def start(self, timeout_s: float = 30.0) -> EngineHandle:
        self.process.start()
        if not self._conn.poll(timeout_s):
            self.kill()
            raise EngineError("the engine process did not report ready in time")
        try:
            msg = self._conn.recv()
        except EOFError:
            self.kill()
            raise EngineError("the engine process died while starting") from None
        if "error" in msg:
            self.process.join(5.0)
            self.kill()  # a child that reported an error but did not exit: ended here
            raise EngineError(msg["error"])
        self.rt = msg["rt"]
        self.channel.beat_progress()
        pid = self.process.pid
        assert pid is not None
        self.agent = start_agent(self.channel.name, pid, self.cfg.hung_timeout_s)
        # Return once the agent beats: a session armed before then would see no heartbeat.
        deadline = time.monotonic() + timeout_s
        while self.channel.app_heartbeat()[0] == 0:
            self.channel.beat_progress()
            if time.monotonic() > deadline or not self.agent.is_alive():
                self.kill()
                raise EngineError("the heartbeat agent did not start in time")
            time.sleep(0.01)
        return self

    @property
    def alive(self) -> bool:
        return self.process.is_alive()

    def beat(self) -> None:
        """This side's progress beat: call it from the loop that serves the clinic (at
        least once every :attr:`EngineConfig.hung_timeout_s`); the agent does the rest."""
        self.channel.beat_progress()

    def command(
        self,
        name: str,
        args: tuple[float, ...] = (),
        text: str = "",
        authorised: bool = False,
        timeout_s: float = 1.0,
    ) -> Reply:
        """Send a command and wait for the engine's answer (within a tick; a ``load``
        once its session is built). Thread-safe: an E-STOP never waits behind a load."""
        with self._send_lock:  # the command ring has one producer
            seq = self.channel.send_command(name, args, text, authorised)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._reply_lock:  # replies are read once, then handed to their waiter
                for reply in self.channel.replies():
                    self._replies[reply.seq] = reply
                mine = self._replies.pop(seq, None)
                if len(self._replies) > 256:  # answers nobody waited for (timed out)
                    self._replies.clear()
            if mine is not None:
                return mine
            if not self.alive:
                raise EngineError(f"the engine process is not running: {self.exit_reason()}")
            time.sleep(0.0005)
        raise EngineError(f"no answer to {name!r} within {timeout_s:g} s")

    def exit_reason(self) -> str:
        """Why the process ended, from its last message (or its exit code)."""
        while self._conn.poll(0):
            try:
                self.final = self._conn.recv()
            except EOFError:
                break
        if "error" in self.final:
            return str(self.final["error"])
        return f"exit code {self.process.exitcode}"

    def status(self) -> EngineStatus:
        return self.channel.status()

    def stop(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """Shut the loop down (motors safe), join the process, free the block."""
        if self.alive:
            with contextlib.suppress(ValueError):
                self.channel.send_command("shutdown")
            if self._conn.poll(timeout_s):
                msg = self._conn.recv()
                self.final = msg
            self.process.join(timeout_s)
        self.kill()
        return self.final

    def wait_done(self, timeout_s: float) -> dict[str, Any]:
        """Wait for a run with ``max_seconds`` to finish by itself."""
        if self._conn.poll(timeout_s):
            self.final = self._conn.recv()
        self.process.join(5.0)
        self.kill()
        return self.final

    def kill(self) -> None:
        agent = self.agent
        if agent is not None and agent.is_alive():
            agent.terminate()
            agent.join(2.0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(5.0)
        with contextlib.suppress(FileNotFoundError, ValueError, TypeError):
            self.channel.close()
