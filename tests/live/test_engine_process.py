"""The engine process on the sim rig, end to end through the shared block (generous timing:
the machine is shared and stalls of 10+ ms happen)."""

from __future__ import annotations

import os

from app.engine_host import EngineConfig, EngineHandle, SessionSpec
from app.fault_bench import (
    _MOTOR_L,
    _MOTOR_R,
    _SEQ,
    _STATE,
    Watch,
    arm_until_ready,
    clear_fault_when_quiet,
    fault_name,
    wait_state,
)
from app.heartbeat_agent import AgentReason
from engine.codes import STATE_CODES

X = 2  # telemetry row index of x_m


def test_session_estop_heartbeat_and_shutdown() -> None:
    handle = EngineHandle(
        EngineConfig(rig="sim", cpu=1, session=SessionSpec(rider="steady"), hung_timeout_s=1.0)
    ).start()
    shm_path = f"/dev/shm/{handle.channel.name.lstrip('/')}"
    try:
        assert os.path.exists(shm_path)
        arm_until_ready(handle)  # homing = calibration
        assert handle.command("start").accepted
        wait_state(handle, "running", 5.0)

        watch = Watch(handle)
        watch.wait(2.0)
        rows = [r for _, r in watch.rows]
        assert len(rows) > 500
        assert watch.lost == 0
        seqs = [int(r[_SEQ]) for r in rows]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "telemetry seq has gaps"
        odd = [(r[_SEQ], r[_STATE], fault_name(r)) for r in rows if r[_STATE] != 3.0]
        assert not odd, f"left running: {odd[:3]}"
        assert rows[-1][X] - rows[0][X] > 0.5, "the chair did not move forward"

        # E-stop from the app: zero torque within 2 ticks of the tick that picked it up.
        reply = handle.command("estop")
        assert reply.accepted and reply.tick >= 0
        watch.wait(0.3)
        after = [r for _, r in watch.rows if r[_SEQ] >= reply.tick + 2]
        assert after and all(r[_MOTOR_L] == 0.0 and r[_MOTOR_R] == 0.0 for r in after)
        assert all(r[_STATE] == STATE_CODES["estop"] for r in after)
        assert handle.status().state == STATE_CODES["estop"]

        start = handle.command("start")
        assert not start.accepted and "state is estop" in start.reason
        clear = handle.command("clear_fault", authorised=False)
        assert not clear.accepted and "not authorised" in clear.reason

        # A fresh session, then the app stops beating its progress (hung, 1 s here): the
        # heartbeat agent stops beating, a controlled stop, no auto-resume.
        watch.wait(0.5)  # the quiet a clear needs, beating
        early = handle.command("clear_fault", authorised=True)
        # Refused only while a breach is fresh (an overrun on a busy machine renews it).
        assert early.accepted or "cause still present" in early.reason, early.reason
        clear = early if early.accepted else clear_fault_when_quiet(handle)
        assert clear.accepted, clear.reason
        arm_until_ready(handle)
        assert handle.command("start").accepted
        wait_state(handle, "running", 5.0)
        watch = Watch(handle)
        watch.wait(0.5)
        watch.beating = False
        ok = watch.run_until(lambda: handle.status().state == STATE_CODES["fault"], timeout_s=4.0)
        assert ok, "no fault after the heartbeat stopped"
        watch.wait(0.1)
        assert fault_name(watch.rows[-1][1]) == "app_heartbeat_lost"
        assert handle.channel.agent_reason()[0] == AgentReason.WEB_HUNG
        watch.beating = True
        watch.wait(1.0)
        assert handle.status().state == STATE_CODES["fault"], "resumed by itself"
    finally:
        final = handle.stop()
    assert handle.process.exitcode == 0
    assert final.get("done")
    assert not os.path.exists(shm_path)
