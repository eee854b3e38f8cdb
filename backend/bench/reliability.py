"""Reliability: submit load, kill -9 crash recovery, model swaps under /identify load.

Every trial runs the real ``deixis serve`` in a subprocess on a free loopback port with a
temporary data directory seeded from the small fixture, and checks the SQLite file directly
(``PRAGMA integrity_check`` and the client's log of acknowledged submits). The tests in
``tests/reliability/`` use the same helpers with smaller sizes.
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import secrets
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT_SECONDS = 120.0
NO_LIMIT = 10**9
PLAYERS_PER_ADDRESS = 25


@contextmanager
def open_db(path: Path) -> Iterator[sqlite3.Connection]:
    """A connection to ``path`` that commits on success and is closed afterwards."""
    connection = sqlite3.connect(path)
    try:
        with connection:
            yield connection
    finally:
        connection.close()


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def seed_data_dir(data_dir: Path, admin_token: str) -> Path:
    """Migrate and seed ``data_dir`` from the fixture source and train the first model."""
    from backend.services.bootstrap import start_services
    from backend.settings import Settings

    settings = Settings(data_dir=data_dir, seed_source="fixture", admin_token=admin_token)
    start_services(settings, say=lambda _m: None).close()
    return data_dir


class LiveServer:
    """``deixis serve`` in a subprocess on a free port; its output goes to ``log_path``."""

    def __init__(self, data_dir: Path, admin_token: str, **settings: object) -> None:
        self.data_dir = data_dir
        self.admin_token = admin_token
        self.settings = {
            "submit_rate_per_minute": NO_LIMIT,
            "submit_rate_per_address_per_minute": NO_LIMIT,  # the load all comes from 127.0.0.1
            "gold_share": 0,
            **settings,
        }
        self.log_path = data_dir.parent / f"server-{data_dir.name}.log"
        self.port = 0
        self.process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        """The server's base URL."""
        return f"http://127.0.0.1:{self.port}"

    @property
    def db_path(self) -> Path:
        """The server's SQLite file."""
        return self.data_dir / "deixis.db"

    def _environment(self) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("DEIXIS_")}
        env.update(
            DEIXIS_DATA_DIR=str(self.data_dir),
            DEIXIS_SEED_SOURCE="fixture",
            DEIXIS_ADMIN_TOKEN=self.admin_token,
        )
        env.update({f"DEIXIS_{k.upper()}": str(v) for k, v in self.settings.items()})
        return env

    def start(self) -> LiveServer:
        """Start the server and wait until /health answers with a model version."""
        self.port = free_port()
        log = self.log_path.open("ab")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "backend.cli", "serve", "--port", str(self.port),
             "--log-level", "info", "--no-demo"],
            cwd=ROOT,
            env=self._environment(),
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        log.close()
        deadline = time.monotonic() + START_TIMEOUT_SECONDS
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"the server exited at start:\n{self.log_text()[-3000:]}")
            try:
                health = httpx.get(f"{self.url}/health", timeout=2).json()
                if health.get("model_version"):
                    return self
            except (httpx.HTTPError, ValueError):
                pass
            time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"the server did not start in {START_TIMEOUT_SECONDS:.0f} s")

    def kill9(self) -> None:
        """SIGKILL the server: no shutdown code runs."""
        assert self.process is not None
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(timeout=30)

    def stop(self) -> None:
        """Stop the server gracefully (SIGTERM), SIGKILL after 30 s."""
        if self.process is None or self.process.poll() is not None:
            return
        self.process.terminate()
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.kill9()

    def log_text(self) -> str:
        """Everything the server printed so far."""
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    def admin_headers(self) -> dict[str, str]:
        """Headers of the admin."""
        return {"Authorization": f"Bearer {self.admin_token}"}


class RawConnection:
    """One keep-alive HTTP/1.1 connection on asyncio streams.

    The load generator: httpx's async pool manages about 50 requests/s here at 50 connections
    (wrk: 2,400/s against the same server), so it would measure itself, not the server.
    """

    def __init__(self, url: str) -> None:
        self.port = int(url.rsplit(":", 1)[1])
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None

    async def request(
        self, method: str, path: str, payload: Any = None, headers: dict[str, str] | None = None
    ) -> tuple[int, bytes]:
        """Status and body; ConnectionError if the server is gone."""
        body = json.dumps(payload).encode() if payload is not None else b""
        lines = [f"{method} {path} HTTP/1.1", "Host: 127.0.0.1",
                 "Content-Type: application/json", f"Content-Length: {len(body)}"]
        lines += [f"{k}: {v}" for k, v in (headers or {}).items()]
        try:
            if self._writer is None:
                self._reader, self._writer = await asyncio.open_connection("127.0.0.1", self.port)
            assert self._reader is not None
            self._writer.write(("\r\n".join(lines) + "\r\n\r\n").encode() + body)
            await self._writer.drain()
            status_line = await self._reader.readline()
            if not status_line:
                raise ConnectionError("the server closed the connection")
            status = int(status_line.split()[1])
            length, close = 0, False
            while (line := await self._reader.readline()) not in (b"\r\n", b""):
                name, _, value = line.decode("latin-1").partition(":")
                if name.strip().lower() == "content-length":
                    length = int(value)
                elif name.strip().lower() == "connection":
                    close = value.strip().lower() == "close"
            data = await self._reader.readexactly(length)
        except (OSError, EOFError, ValueError, IndexError) as exc:
            self.close()
            raise ConnectionError(str(exc)) from exc
        if close:
            self.close()
        return status, data

    def close(self) -> None:
        """Drop the connection (the next request opens a new one)."""
        if self._writer is not None:
            self._writer.close()
        self._reader = self._writer = None


@dataclass
class Player:
    """A simulated player: token, the task they answer, and its objects."""

    token: str
    task_id: int
    objects: list[str]

    def headers(self) -> dict[str, str]:
        """Headers of this player."""
        return {"X-Player-Token": self.token}

    def body(self, client_id: str, rng: random.Random) -> dict[str, Any]:
        """A valid submit with ``client_id`` (one or two of the task's objects)."""
        chosen = rng.sample(self.objects, k=min(len(self.objects), rng.choice((1, 2))))
        return {"task_id": self.task_id, "outcome": "selected", "selected": chosen,
                "client_id": client_id}


@dataclass
class SubmitLog:
    """The client's view: what was acknowledged, what was sent without an answer."""

    acknowledged: set[str] = field(default_factory=set)
    unacknowledged: dict[str, tuple[Player, dict[str, Any]]] = field(default_factory=dict)
    latencies: list[float] = field(default_factory=list)
    statuses: Counter[int] = field(default_factory=Counter)
    #: statuses of resubmits after a crash: 200 = stored before the kill, 201 = stored now
    resubmits: Counter[int] = field(default_factory=Counter)
    elapsed: float = 0.0

    @property
    def server_errors(self) -> int:
        """Answers with a 5xx status."""
        return sum(n for s, n in self.statuses.items() if s >= 500)

    def rate(self) -> float:
        """Acknowledged submits per second."""
        return len(self.latencies) / self.elapsed if self.elapsed else 0.0

    def p99_ms(self) -> float:
        """99th percentile latency of acknowledged submits, in ms."""
        return float(np.percentile(self.latencies, 99) * 1000) if self.latencies else 0.0


def make_players(url: str, n: int) -> list[Player]:
    """Create ``n`` players, each with their first task."""
    players = []
    for i in range(n):
        # New players are limited per client address: 25 come from each loopback address.
        transport = httpx.HTTPTransport(local_address=f"127.0.0.{2 + i // PLAYERS_PER_ADDRESS}")
        with httpx.Client(base_url=url, timeout=30, transport=transport) as client:
            created = client.post("/api/players", json={"display_name": f"load-{i}"})
            created.raise_for_status()
            token = created.json()["token"]
            task = client.get("/api/tasks/next", headers={"X-Player-Token": token}).json()
        objects = [o["id"] for o in task["objects"]]
        players.append(Player(token, int(task["task_id"]), objects))
    return players


async def _play(url: str, player: Player, deadline: float, log: SubmitLog, seed: int) -> None:
    rng = random.Random(seed)
    connection = RawConnection(url)
    while time.monotonic() < deadline:
        client_id = uuid.uuid4().hex
        body = player.body(client_id, rng)
        log.unacknowledged[client_id] = (player, body)
        start = time.perf_counter()
        try:
            status, _ = await connection.request("POST", "/api/selections", body, player.headers())
        except ConnectionError:
            return  # the server went away; this submit stays unacknowledged
        log.statuses[status] += 1
        if status in (200, 201):
            log.latencies.append(time.perf_counter() - start)
            log.acknowledged.add(client_id)
            del log.unacknowledged[client_id]
        elif status < 500:
            del log.unacknowledged[client_id]  # refused: nothing was to be stored
    connection.close()


async def _submit_load(url: str, players: list[Player], seconds: float, log: SubmitLog) -> None:
    deadline = time.monotonic() + seconds
    start = time.monotonic()
    await asyncio.gather(*(_play(url, p, deadline, log, i) for i, p in enumerate(players)))
    log.elapsed += time.monotonic() - start


def submit_load(url: str, players: list[Player], seconds: float, log: SubmitLog | None = None
                ) -> SubmitLog:
    """Every player submits in a loop for ``seconds`` (or until the server goes away)."""
    log = log or SubmitLog()
    asyncio.run(_submit_load(url, players, seconds, log))
    return log


def resubmit_unacknowledged(url: str, log: SubmitLog) -> Counter[int]:
    """Send every unacknowledged submit again with its client id; statuses of the answers."""
    statuses: Counter[int] = Counter()
    with httpx.Client(base_url=url, timeout=30) as client:
        for client_id, (player, body) in list(log.unacknowledged.items()):
            response = client.post("/api/selections", json=body, headers=player.headers())
            statuses[response.status_code] += 1
            if response.status_code in (200, 201):
                log.acknowledged.add(client_id)
                del log.unacknowledged[client_id]
    return statuses


def integrity(db_path: Path) -> list[str]:
    """The lines of ``PRAGMA integrity_check`` (``["ok"]`` for an intact file)."""
    with open_db(db_path) as connection:
        return [row[0] for row in connection.execute("PRAGMA integrity_check")]


def stored_client_ids(db_path: Path) -> Counter[str]:
    """How many selection rows each client id has."""
    with open_db(db_path) as connection:
        rows = connection.execute("SELECT client_id FROM selections").fetchall()
    return Counter(r[0] for r in rows)


@dataclass(frozen=True)
class StoreAudit:
    """The store checked against the client's log."""

    integrity: list[str]
    lost: int
    duplicated: int
    unacknowledged_stored: int
    unacknowledged: int


def audit(db_path: Path, log: SubmitLog) -> StoreAudit:
    """Lost (acknowledged, not stored) and duplicated rows; unacknowledged ones that are stored."""
    counts = stored_client_ids(db_path)
    lost = sum(1 for c in log.acknowledged if counts[c] == 0)
    duplicated = sum(1 for c, n in counts.items() if n > 1)
    half = sum(1 for c in log.unacknowledged if counts[c] > 0)
    return StoreAudit(integrity(db_path), lost, duplicated, half, len(log.unacknowledged))


async def _load_then_kill(
    server: LiveServer, players: list[Player], log: SubmitLog, delay: float
) -> None:
    load = asyncio.create_task(_submit_load(server.url, players, 30.0, log))
    await asyncio.sleep(delay)
    server.kill9()
    await load


def crash_trials(
    server: LiveServer, players: list[Player], kills: int, rng: random.Random
) -> tuple[SubmitLog, list[StoreAudit]]:
    """Kill -9 the server at a random moment of a submit load, ``kills`` times, and audit."""
    log = SubmitLog()
    audits = []
    for _ in range(kills):
        delay = rng.uniform(0.3, 1.5)
        asyncio.run(_load_then_kill(server, players, log, delay))
        server.start()
        log.resubmits.update(resubmit_unacknowledged(server.url, log))
        audits.append(audit(server.db_path, log))
    return log, audits


def active_version(db_path: Path) -> str | None:
    """The version the store marks active."""
    with open_db(db_path) as connection:
        row = connection.execute("SELECT version FROM model_versions WHERE active").fetchone()
    return row[0] if row else None


def job_state(db_path: Path, job_id: int) -> str:
    """The stored state of a retrain job."""
    with open_db(db_path) as connection:
        row = connection.execute("SELECT state FROM retrain_jobs WHERE id = ?", (job_id,))
        return str(row.fetchone()[0])


def kill_during_retrain(server: LiveServer, attempts: int = 5) -> dict[str, Any]:
    """Start a retrain, kill -9 while its job runs, restart; what the store holds afterwards."""
    for _ in range(attempts):
        before = active_version(server.db_path)
        response = httpx.post(f"{server.url}/api/admin/retrain", headers=server.admin_headers(),
                              json={"include_synthetic": True}, timeout=30)
        job_id = int(response.json()["job_id"])
        deadline = time.monotonic() + 60
        while job_state(server.db_path, job_id) == "queued" and time.monotonic() < deadline:
            time.sleep(0.005)
        server.kill9()
        state_at_kill = job_state(server.db_path, job_id)
        server.start()
        if state_at_kill == "running":
            health = httpx.get(f"{server.url}/health", timeout=10).json()
            return {
                "before": before,
                "active_after": active_version(server.db_path),
                "served_after": health["model_version"],
                "integrity": integrity(server.db_path),
            }
    raise RuntimeError(f"the retrain finished before every one of {attempts} kills")


@dataclass
class SwapLog:
    """Responses of /identify during retrains."""

    ok: int = 0
    failed: Counter[str] = field(default_factory=Counter)
    versions: Counter[str] = field(default_factory=Counter)
    #: (version named, wall-clock time the answer arrived)
    answers: list[tuple[str, float]] = field(default_factory=list)
    latencies: list[float] = field(default_factory=list)
    retrains: int = 0
    elapsed: float = 0.0


async def _identify_client(
    url: str, stop: asyncio.Event, log: SwapLog, environment_id: str, text: str
) -> None:
    body = {"description": text, "environment_id": environment_id}
    connection = RawConnection(url)
    while not stop.is_set():
        start = time.perf_counter()
        try:
            status, data = await connection.request("POST", "/identify", body)
        except ConnectionError:
            log.failed["connection"] += 1
            continue
        if status != 200:
            log.failed[str(status)] += 1
            continue
        version = json.loads(data)["model_version"]
        log.ok += 1
        log.versions[version] += 1
        log.answers.append((version, time.time()))
        log.latencies.append(time.perf_counter() - start)
    connection.close()


async def _retrain_loop(client: httpx.AsyncClient, server: LiveServer, deadline: float,
                        log: SwapLog, min_retrains: int, stop: asyncio.Event) -> None:
    try:
        await _retrain_until(client, server, deadline, log, min_retrains)
    finally:
        stop.set()


async def _retrain_until(client: httpx.AsyncClient, server: LiveServer, deadline: float,
                         log: SwapLog, min_retrains: int) -> None:
    """Retrain until ``deadline`` and at least ``min_retrains`` times (at most 120 s more)."""
    while time.monotonic() < deadline or (
        log.retrains < min_retrains and time.monotonic() < deadline + 120
    ):
        response = await client.post("/api/admin/retrain", headers=server.admin_headers())
        job_id = response.json()["job_id"]
        while time.monotonic() < deadline + 60:
            job = (await client.get(f"/api/admin/retrain/{job_id}",
                                    headers=server.admin_headers())).json()
            if job["state"] in ("done", "failed"):
                log.retrains += job["state"] == "done"
                break
            await asyncio.sleep(0.05)


def swap_under_load(
    server: LiveServer, clients: int, seconds: float, min_retrains: int = 2
) -> SwapLog:
    """``clients`` call /identify in loops while the admin retrains again and again (for
    ``seconds`` and at least ``min_retrains`` times; the clients run until the last swap)."""
    env = httpx.get(f"{server.url}/api/environments", timeout=10).json()[0]["id"]
    log = SwapLog()

    async def main() -> None:
        stop = asyncio.Event()
        async with httpx.AsyncClient(base_url=server.url, timeout=60) as client:
            deadline = time.monotonic() + seconds
            start = time.monotonic()
            await asyncio.gather(
                _retrain_loop(client, server, deadline, log, min_retrains, stop),
                *(_identify_client(server.url, stop, log, env, "left") for _ in range(clients)),
            )
            log.elapsed = time.monotonic() - start

    asyncio.run(main())
    return log


def version_times(server: LiveServer) -> dict[str, float]:
    """Each stored model version and when it was created (epoch seconds)."""
    models = httpx.get(f"{server.url}/api/admin/models", headers=server.admin_headers(),
                       timeout=30).json()
    return {m["version"]: datetime.fromisoformat(m["created_at"]).timestamp() for m in models}


def anachronisms(log: SwapLog, created: dict[str, float], slack: float = 0.5) -> int:
    """Answers naming a version unknown to the store or created after the answer arrived."""
    return sum(
        1 for version, at in log.answers
        if version not in created or created[version] > at + slack
    )


def _print_submit(label: str, log: SubmitLog, found: StoreAudit) -> dict[str, Any]:
    figures = {
        "acknowledged": len(log.acknowledged),
        "submits_per_s": round(log.rate(), 1),
        "p99_ms": round(log.p99_ms(), 1),
        "server_errors": log.server_errors,
        "lost": found.lost,
        "duplicated": found.duplicated,
        "unacknowledged_stored": found.unacknowledged_stored,
        "integrity": found.integrity,
    }
    print(f"   {label}: " + ", ".join(f"{k} {v}" for k, v in figures.items()))
    return figures


def run(quick: bool) -> dict[str, Any]:
    """Submit load, kill -9 crash trials, kill during retrain, swaps under /identify load."""
    players_n, load_s, kills, swap_s = (10, 5.0, 3, 5.0) if quick else (50, 60.0, 20, 30.0)
    token = secrets.token_urlsafe(24)
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="deixis-reliability-") as tmp:
        template = seed_data_dir(Path(tmp) / "template", token)
        for name in ("load", "crash", "swap"):
            subprocess.run(["cp", "-r", str(template), str(Path(tmp) / name)], check=True)

        server = LiveServer(Path(tmp) / "load", token).start()
        try:
            players = make_players(server.url, players_n)
            log = submit_load(server.url, players, load_s)
        finally:
            server.stop()
        results["load"] = _print_submit(f"{players_n} players, {load_s:.0f} s", log,
                                        audit(server.db_path, log))

        server = LiveServer(Path(tmp) / "crash", token).start()
        try:
            players = make_players(server.url, min(players_n, 16))
            log, audits = crash_trials(server, players, kills, random.Random(7))
            results["crash"] = _print_submit(f"{kills} kill -9 during submits", log, audits[-1])
            results["crash"]["audits_clean"] = sum(
                a.integrity == ["ok"] and a.lost == 0 and a.duplicated == 0 for a in audits
            )
            results["crash"]["resubmitted"] = dict(log.resubmits)
            print(f"   {results['crash']['audits_clean']} of {kills} restarts audited clean; "
                  f"in flight at the kills and resubmitted: {dict(log.resubmits)} "
                  "(200: stored before the kill, 201: stored by the resubmit)")
            results["retrain_kill"] = kill_during_retrain(server)
            print(f"   kill -9 during a retrain: {results['retrain_kill']}")
        finally:
            server.stop()

        server = LiveServer(Path(tmp) / "swap", token, identify_cache_size=0).start()
        try:
            swap = swap_under_load(server, 32, swap_s)
            bad = anachronisms(swap, version_times(server))
        finally:
            server.stop()
        results["swap"] = {
            "identify_ok": swap.ok,
            "failed": dict(swap.failed),
            "retrains": swap.retrains,
            "versions_served": len(swap.versions),
            "anachronisms": bad,
            "identify_per_s": round(swap.ok / swap.elapsed, 1),
            "p99_ms": round(float(np.percentile(swap.latencies, 99) * 1000), 1),
        }
        print("   swap under 32 /identify clients: "
              + ", ".join(f"{k} {v}" for k, v in results["swap"].items()))
    return results
