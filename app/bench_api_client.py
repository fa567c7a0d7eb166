"""The API workload of ``wheelsim bench api``: closed-loop clients on loopback (asyncio).

Each of N clients sends its next request the moment the last one returns, until a deadline,
with a clinic-like mix: mostly reads (the health probe, the patient and session lists, one
session, its events) and 10 % writes (a new patient, a patient's notes). Clients sign in
before the clock starts (:class:`ClientAuth`): a browser by its own cookie login, which
sends the CSRF token on writes, or an integration by a shared bearer token. Every request's
latency and status is kept; a 5xx or a transport error (status 0 here) is an error.
"""

from __future__ import annotations

import asyncio
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np

MIX: tuple[tuple[str, float], ...] = (
    ("health", 0.15),
    ("patients", 0.20),
    ("sessions", 0.20),
    ("session", 0.15),
    ("events", 0.20),
    ("create_patient", 0.05),
    ("patch_patient", 0.05),
)
"""Request kinds and their shares (writes: 10 %)."""
KINDS = tuple(k for k, _ in MIX)
WRITES = frozenset({"create_patient", "patch_patient"})
TRANSPORT_ERROR = 0
"""The status recorded for a request that got no HTTP answer (timeout, reset, refused)."""


@dataclass(frozen=True)
class ClientAuth:
    """How one client signs its requests: headers (bearer or CSRF) and its login cookie."""

    headers: dict[str, str]
    cookies: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class LoadTarget:
    """The server and the records the read requests name."""

    base_url: str
    session_id: int
    patient_id: int


@dataclass(frozen=True)
class RequestSample:
    kind: str
    status: int
    latency_s: float

    @property
    def failed(self) -> bool:
        return self.status >= 500 or self.status == TRANSPORT_ERROR


@dataclass(frozen=True)
class LatencySummary:
    """Percentiles of request latency [ms] (nearest rank, so every figure was measured)."""

    requests: int
    p50_ms: float
    p95_ms: float
    p99_ms: float
    max_ms: float

    @classmethod
    def of(cls, latencies_s: Sequence[float]) -> LatencySummary:
        if not latencies_s:
            nan = float("nan")
            return cls(0, nan, nan, nan, nan)
        ms = 1e3 * np.asarray(latencies_s, dtype=np.float64)
        p50, p95, p99 = np.quantile(ms, (0.5, 0.95, 0.99), method="higher")
        return cls(len(ms), float(p50), float(p95), float(p99), float(ms.max()))

    def as_dict(self) -> dict[str, float]:
        return {"p50": self.p50_ms, "p95": self.p95_ms, "p99": self.p99_ms, "max": self.max_ms}


@dataclass(frozen=True)
class LoadResult:
    """Every request of one load run, the run's wall time (first send to last answer) and
    the CPU time the clients' own process used meanwhile (they share the machine)."""

    samples: tuple[RequestSample, ...]
    wall_s: float
    cpu_s: float

    @property
    def errors(self) -> int:
        return sum(1 for s in self.samples if s.failed)

    @property
    def rps(self) -> float:
        return len(self.samples) / self.wall_s if self.wall_s > 0.0 else 0.0

    def latency(self, kind: str | None = None) -> LatencySummary:
        return LatencySummary.of(
            [s.latency_s for s in self.samples if kind is None or s.kind == kind]
        )

    def status_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for s in self.samples:
            key = "error" if s.status == TRANSPORT_ERROR else str(s.status)
            counts[key] = counts.get(key, 0) + 1
        return dict(sorted(counts.items()))


def patient_body(identifier: str) -> dict[str, Any]:
    return {
        "identifier": identifier,
        "full_name": f"Bench Patient {identifier}",
        "body_mass_kg": 72.0,
        "wheelchairs": [
            {
                "name": "rigid",
                "chair_mass_kg": 12.0,
                "wheel_radius_m": 0.305,
                "rim_radius_m": 0.27,
                "track_width_m": 0.56,
                "com_offset_m": 0.12,
            }
        ],
    }


class _Client:
    """One closed-loop client: its own connection, its own random stream and patients."""

    def __init__(self, index: int, target: LoadTarget, rng: random.Random) -> None:
        self.index = index
        self.target = target
        self.rng = rng
        self.created: list[int] = []
        self.n = 0

    def next_request(self) -> tuple[str, str, str, dict[str, Any] | None]:
        """``(kind, method, path, json body)`` of the next request."""
        kind = self.rng.choices(KINDS, weights=[w for _, w in MIX])[0]
        sid = self.target.session_id
        self.n += 1
        if kind == "health":
            return kind, "GET", "/api/health", None
        if kind == "patients":
            return kind, "GET", "/api/patients", None
        if kind == "sessions":
            return kind, "GET", "/api/sessions", None
        if kind == "session":
            return kind, "GET", f"/api/sessions/{sid}", None
        if kind == "events":
            return kind, "GET", f"/api/sessions/{sid}/events", None
        if kind == "create_patient":
            body = patient_body(f"BENCH-{self.index}-{self.n}")
            return kind, "POST", "/api/patients", body
        pid = self.rng.choice(self.created) if self.created else self.target.patient_id
        notes = f"bench note {self.index}.{self.n}"
        return kind, "PATCH", f"/api/patients/{pid}", {"notes": notes}

    async def run(
        self, auth: ClientAuth, deadline: float, timeout_s: float, out: list[RequestSample]
    ) -> None:
        async with httpx.AsyncClient(
            base_url=self.target.base_url,
            headers=auth.headers,
            cookies=auth.cookies,
            timeout=timeout_s,
        ) as http:
            while time.monotonic() < deadline:
                kind, method, path, body = self.next_request()
                t0 = time.perf_counter()
                try:
                    reply = await http.request(method, path, json=body)
                    status = reply.status_code
                except httpx.HTTPError:
                    reply, status = None, TRANSPORT_ERROR
                out.append(RequestSample(kind, status, time.perf_counter() - t0))
                if kind == "create_patient" and reply is not None and status == 201:
                    self.created.append(int(reply.json()["id"]))
                if status == TRANSPORT_ERROR:
                    await asyncio.sleep(0.05)  # a dead server must not be spun against


async def _run_load(
    target: LoadTarget,
    auths: Sequence[ClientAuth],
    seconds: float,
    timeout_s: float,
    seed: int,
    progress: Callable[[float], None] | None,
) -> LoadResult:
    out: list[RequestSample] = []
    clients = [_Client(i, target, random.Random(seed * 1000 + i)) for i in range(len(auths))]
    t0, cpu0 = time.monotonic(), time.process_time()
    deadline = t0 + seconds
    tasks = [
        asyncio.create_task(c.run(auth, deadline, timeout_s, out))
        for c, auth in zip(clients, auths, strict=True)
    ]
    while not all(t.done() for t in tasks):
        if progress is not None:
            progress(min(1.0, (time.monotonic() - t0) / seconds))
        await asyncio.wait(tasks, timeout=0.5)
    for t in tasks:
        t.result()  # a bug in a client is raised here, not lost
    return LoadResult(tuple(out), time.monotonic() - t0, time.process_time() - cpu0)


def run_load(
    target: LoadTarget,
    auths: Sequence[ClientAuth],
    seconds: float,
    timeout_s: float = 10.0,
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
) -> LoadResult:
    """``len(auths)`` concurrent clients for ``seconds`` (in-flight requests then finish).

    ``progress`` gets the done fraction about twice a second.
    """
    return asyncio.run(_run_load(target, auths, seconds, timeout_s, seed, progress))
