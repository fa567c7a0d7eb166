"""Abuse while a patient session runs: no request from outside may stop it.

``wheelsim serve`` on the sim rig runs a virtual-rider session; for ``ABUSE_S`` seconds,
threads send oversized bodies, deeply nested JSON, invalid Unicode and high-rate requests,
signed in and not. The session must still be running when the test stops it, no answer may
be a 5xx, and ``/api/health`` must answer within 1 s throughout. The figures are printed
(``pytest -s``) and quoted in the README.
"""

from __future__ import annotations

import json
import statistics
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator

import httpx
import pytest

from app.bench_api import BENCH_USER, _login, _ok
from app.bench_api_client import patient_body
from app.bench_api_server import ServerUnderTest, bench_database
from app.bench_soak_app import session_body

ABUSE_S = 30.0
HEALTH_LIMIT_S = 1.0
OVERSIZED_BYTES = 64 << 20


def _oversized() -> Iterator[bytes]:
    chunk = b"[" * (1 << 20)
    for _ in range(OVERSIZED_BYTES >> 20):
        yield chunk


def _attacks(token: str) -> dict[str, Callable[[httpx.Client], httpx.Response]]:
    bearer = {"Authorization": f"Bearer {token}"}
    as_json = {"Content-Type": "application/json"}
    nested = "[" * 400_000 + "]" * 400_000  # under the 1 MiB limit: parsed, not refused
    surrogate = '{"username": "\\ud800", "password": "x"}'
    patient = json.dumps(patient_body("ABUSE-1"))[:-1] + ', "full_name": "\\udfff"}'
    return {
        "oversized, anonymous": lambda c: c.post(
            "/api/auth/login", content=_oversized(), headers=as_json
        ),
        "oversized, signed in": lambda c: c.post(
            "/api/patients",
            content=b"{" * (2 << 20),
            headers={**bearer, **as_json},
        ),
        "nested, anonymous": lambda c: c.post("/api/auth/login", content=nested, headers=as_json),
        "nested, signed in": lambda c: c.post(
            "/api/patients", content=nested, headers={**bearer, **as_json}
        ),
        "bad unicode, anonymous": lambda c: c.post(
            "/api/auth/login", content=surrogate, headers=as_json
        ),
        "bad utf-8, anonymous": lambda c: c.post(
            "/api/auth/login", content=b'{"username": "\xff\xfe", "password": "x"}', headers=as_json
        ),
        "bad unicode, signed in": lambda c: c.post(
            "/api/patients", content=patient, headers={**bearer, **as_json}
        ),
        "high rate, anonymous": lambda c: c.get("/api/patients", params={"q": "%"}),
        "wrong passwords": lambda c: c.post(
            "/api/auth/login", json={"username": BENCH_USER, "password": "guess"}
        ),
        "high rate, signed in": lambda c: c.get(
            "/api/patients", params={"q": "%_"}, headers=bearer
        ),
    }


def _attacker(
    base_url: str,
    name: str,
    send: Callable[[httpx.Client], httpx.Response],
    stop: threading.Event,
    codes: dict[str, Counter[str]],
) -> None:
    counts = codes[name]
    with httpx.Client(base_url=base_url, timeout=10.0) as client:
        while not stop.is_set():
            try:
                counts[str(send(client).status_code)] += 1
            except httpx.HTTPError as exc:  # a body cut off at its limit, a reset
                counts[type(exc).__name__] += 1


@pytest.mark.slow
def test_abuse_does_not_stop_a_running_session() -> None:
    with bench_database("wheelsim-abuse-", BENCH_USER) as (data_dir, db_url, password):
        server = ServerUnderTest(data_dir, db_url)
        try:
            with (
                httpx.Client(base_url=server.base_url, timeout=30.0) as http,
                httpx.Client(base_url=server.base_url, timeout=10.0) as probe,
            ):
                server.wait_healthy(probe, 60.0)
                headers = {"X-CSRF-Token": _login(http, password)}
                token = _ok(
                    http.post("/api/auth/tokens", json={"name": "abuse"}, headers=headers),
                    "token",
                )["token"]
                body = session_body(http, headers, "RUN-1", "steady")  # mixed_course
                sid = _ok(http.post("/api/sessions", json=body, headers=headers), "session")["id"]
                _ok(http.post(f"/api/sessions/{sid}/start", headers=headers), "start")
                deadline = time.monotonic() + 60.0
                while probe.get("/api/health").json()["engine"]["state"] != "running":
                    assert time.monotonic() < deadline, "the session did not start in 60 s"
                    time.sleep(0.1)

                stop = threading.Event()
                codes: dict[str, Counter[str]] = {}
                threads = []
                for name, send in _attacks(token).items():
                    codes[name] = Counter()
                    t = threading.Thread(
                        target=_attacker, args=(server.base_url, name, send, stop, codes)
                    )
                    threads.append(t)
                health_s: list[float] = []
                states: Counter[str] = Counter()
                for t in threads:
                    t.start()
                end = time.monotonic() + ABUSE_S
                try:
                    while time.monotonic() < end:
                        t0 = time.monotonic()
                        reply = probe.get("/api/health")
                        health_s.append(time.monotonic() - t0)
                        states[reply.json()["engine"]["state"]] += 1
                        time.sleep(0.1)
                finally:
                    stop.set()
                    for t in threads:
                        t.join(30.0)
                engine = probe.get("/api/health").json()["engine"]
                still = engine["state"]
                stopped = http.post(f"/api/sessions/{sid}/stop", headers=headers)
                ended = _ok(http.get(f"/api/sessions/{sid}"), "session")
        finally:
            server.stop()

    sent = {name: sum(c.values()) for name, c in codes.items()}
    figures = {
        "seconds": ABUSE_S,
        "requests_sent": sum(sent.values()),
        "per_attack": {name: dict(c) for name, c in codes.items()},
        "health_samples": len(health_s),
        "health_p50_ms": round(1e3 * statistics.median(health_s), 1),
        "health_p99_ms": round(1e3 * sorted(health_s)[int(0.99 * (len(health_s) - 1))], 1),
        "health_max_ms": round(1e3 * max(health_s), 1),
        "engine_states_seen": dict(states),
        "session_state_at_stop": still,
        "session_ended": ended["state"],
    }
    print("\nabuse figures:", json.dumps(figures))
    fivexx = {n: dict(c) for n, c in codes.items() if any(k.startswith("5") for k in c)}
    assert not fivexx, fivexx
    assert all(n > 0 for n in sent.values()), sent
    assert states == {"running": len(health_s)}, (states, engine)
    assert still == "running", engine
    assert stopped.status_code == 200 and ended["state"] == "completed", ended
    assert max(health_s) < HEALTH_LIMIT_S, figures
