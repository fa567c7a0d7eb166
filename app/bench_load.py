"""A realistic web workload for ``wheelsim bench loop --load web``, in other processes.

A FastAPI app served by uvicorn on 127.0.0.1 (an ephemeral port) whose one route does what
the clinic's web side does per request: serialise a block of telemetry to JSON and write
it to SQLite (WAL) in one transaction; plus client processes that keep several connections
busy against it. Everything listens on loopback only and stops by itself after its time.
"""

from __future__ import annotations

import http.client
import json
import multiprocessing as mp
import socket
import sqlite3
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _serve(port: int, db_path: str, seconds: float) -> None:
    import uvicorn
    from fastapi import FastAPI

    app = FastAPI()
    db = sqlite3.connect(db_path, check_same_thread=False)
    db.execute("PRAGMA journal_mode=WAL")
    db.execute("CREATE TABLE IF NOT EXISTS telemetry (seq INTEGER, t REAL, data TEXT)")
    lock = threading.Lock()
    counter = {"seq": 0}

    @app.get("/telemetry")
    def telemetry() -> dict[str, Any]:
        # One second of 1 kHz telemetry with 20 fields: the size a live client pulls.
        base = counter["seq"]
        rows = [
            {
                "seq": base + i,
                "t": (base + i) * 1e-3,
                **{f"f{k}": (base + i) * 0.1 + k for k in range(20)},
            }
            for i in range(1000)
        ]
        payload = json.dumps(rows)
        with lock:
            db.executemany(
                "INSERT INTO telemetry VALUES (?, ?, ?)",
                [(r["seq"], r["t"], payload[:64]) for r in rows],
            )
            db.commit()
            counter["seq"] = base + 1000
        return {"n": len(rows), "bytes": len(payload)}

    config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", workers=1)
    server = uvicorn.Server(config)
    timer = threading.Timer(seconds, lambda: setattr(server, "should_exit", True))
    timer.daemon = True
    timer.start()
    server.run()


def _client(port: int, seconds: float, connections: int, out: Any, stop: Any) -> None:
    deadline = time.monotonic() + seconds
    latencies: list[float] = []
    errors = [0]

    def worker() -> None:
        conn = None
        while time.monotonic() < deadline and not stop.is_set():
            try:
                if conn is None:
                    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
                t0 = time.perf_counter()
                conn.request("GET", "/telemetry")
                conn.getresponse().read()
                latencies.append(time.perf_counter() - t0)
            except (OSError, http.client.HTTPException):
                errors[0] += 1
                conn = None
                time.sleep(0.05)

    threads = [threading.Thread(target=worker, daemon=True) for _ in range(connections)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    out.put({"requests": len(latencies), "errors": errors[0], "latencies": latencies})


@dataclass
class WebLoad:
    """Start with :meth:`start`; :meth:`stop` joins everything and returns the figures."""

    seconds: float
    connections: int = 8

    def start(self) -> None:
        ctx = mp.get_context("spawn")
        self._dir = tempfile.TemporaryDirectory(prefix="wheelsim-load-")
        self._port = _free_port()
        db = str(Path(self._dir.name) / "load.sqlite")
        # The server outlives the client by a margin so the last requests complete.
        self._server = ctx.Process(
            target=_serve, args=(self._port, db, self.seconds + 3.0), daemon=True
        )
        self._server.start()
        self._wait_listening(10.0)
        self._queue: Any = ctx.Queue()
        self._stop = ctx.Event()
        self._client = ctx.Process(
            target=_client,
            args=(self._port, self.seconds, self.connections, self._queue, self._stop),
            daemon=True,
        )
        self._client.start()

    def _wait_listening(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self._port), timeout=0.2):
                    return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError("the load server did not start listening in time")

    def stop(self) -> dict[str, Any]:
        result: dict[str, Any] = {"requests": 0, "errors": 0}
        self._stop.set()
        try:
            data = self._queue.get(timeout=self.seconds + 15.0)
            lat = sorted(data["latencies"])
            result = {
                "requests": data["requests"],
                "errors": data["errors"],
                "latency_ms_p50": 1e3 * lat[len(lat) // 2] if lat else None,
                "latency_ms_p99": 1e3 * lat[int(0.99 * (len(lat) - 1))] if lat else None,
            }
        finally:
            for proc in (self._client, self._server):
                proc.join(timeout=10.0)
                if proc.is_alive():
                    proc.terminate()
                    proc.join(timeout=5.0)
            self._dir.cleanup()
        return result
