"""HTTP API under load: /identify vs a trivial endpoint (wrk, 32 connections), and submits.

Starts the real app under uvicorn (uvloop + httptools when installed) in a subprocess on a free
loopback port with a temporary SQLite store, and drives it with Debian's ``wrk``. Figures:
requests/s, p50 and p99 latency of ``POST /identify`` (stored environment) and of a trivial
async POST of the same server, their ratio (target >= 0.7, p99 < 15 ms); submit-selection
throughput (target >= 1,000/s) with every acknowledged selection stored exactly once.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

CONNECTIONS = 32
N_PLAYERS = 25  # the server allows 30 new players per minute per client address

_REPORT_LUA = """
done = function(summary, latency, requests)
  io.write(string.format("P50 %d\\nP99 %d\\nRPS %f\\nN %d\\nERR %d\\n",
    latency:percentile(50), latency:percentile(99),
    summary.requests / (summary.duration / 1e6), summary.requests,
    summary.errors.status + summary.errors.connect + summary.errors.read
    + summary.errors.write + summary.errors.timeout))
end
"""

_POST_LUA = (
    """
wrk.method = "POST"
wrk.body = [[{body}]]
wrk.headers["Content-Type"] = "application/json"
"""
    + _REPORT_LUA
)

_SUBMIT_LUA = """
counter = 0
thread_id = 0
created = 0
local threads = {{}}
setup = function(thread)
  thread:set("thread_id", #threads + 1)
  table.insert(threads, thread)
end
local tokens = {{{tokens}}}
request = function()
  counter = counter + 1
  local token = tokens[(counter + thread_id) % #tokens + 1]
  local body = string.format(
    '{{"task_id": {task_id}, "outcome": "selected", "selected": ["a"], '
    .. '"client_id": "bench-%d-%d"}}', thread_id, counter)
  return wrk.format("POST", "/api/selections",
    {{["Content-Type"] = "application/json", ["X-Player-Token"] = token}}, body)
end
response = function(status, headers, body)
  if status == 201 then created = created + 1 end
end
done = function(summary, latency, requests)
  local total = 0
  for _, t in ipairs(threads) do total = total + t:get("created") end
  io.write(string.format("P50 %d\\nP99 %d\\nRPS %f\\nN %d\\nCREATED %d\\nERR %d\\n",
    latency:percentile(50), latency:percentile(99),
    summary.requests / (summary.duration / 1e6), summary.requests, total,
    summary.errors.status + summary.errors.connect + summary.errors.read
    + summary.errors.write + summary.errors.timeout))
end
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _request(
    url: str, body: dict[str, Any] | None = None, headers: dict[str, str] | None = None
) -> Any:
    data = json.dumps(body).encode() if body is not None else None
    request = urllib.request.Request(
        url, data=data, headers={"Content-Type": "application/json", **(headers or {})}
    )
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.loads(response.read())


def _start_server(
    data_dir: Path, port: int, seed_source: str, cache_size: int
) -> subprocess.Popen[bytes]:
    log = open(data_dir / "server.log", "ab")  # noqa: SIM115 (the server process owns it)
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "backend.bench._api_server",
            str(data_dir),
            str(port),
            seed_source,
            str(cache_size),
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    deadline = time.monotonic() + 600  # first start seeds and trains
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"the benchmark server exited; see {data_dir / 'server.log'}")
        try:
            _request(f"http://127.0.0.1:{port}/health")
            return process
        except OSError:
            time.sleep(0.2)
    process.kill()
    raise RuntimeError("the benchmark server did not start within 600 s")


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` (all its threads), from /proc (Linux)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _wrk(url: str, script: str, seconds: int, server_pid: int | None = None) -> dict[str, float]:
    """wrk's figures; with ``server_pid``, also the server's CPU time per request (CPU_US).

    CPU per request varies far less with what else runs on the machine than requests/s do.
    """
    with tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False) as f:
        f.write(script)
        path = f.name
    cpu_before = _cpu_seconds(server_pid) if server_pid else None
    try:
        out = subprocess.run(
            ["wrk", "-t2", f"-c{CONNECTIONS}", f"-d{seconds}s", "-s", path, url],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    finally:
        os.unlink(path)
    cpu_after = _cpu_seconds(server_pid) if server_pid else None
    figures = {k: float(v) for k, v in re.findall(r"^([A-Z0-9]+) ([\d.]+)$", out, flags=re.M)}
    if cpu_before is not None and cpu_after is not None and figures.get("N"):
        figures["CPU_US"] = (cpu_after - cpu_before) / figures["N"] * 1e6
    return figures


def _load() -> str:
    """The machine's 1-minute load average (the figures depend on what else runs)."""
    return f"{os.getloadavg()[0]:.1f}"


def _print(name: str, f: dict[str, float]) -> None:
    cpu = f"   server CPU {f['CPU_US']:4.0f} us/req" if "CPU_US" in f else ""
    print(
        f"   {name:<28} {f['RPS']:8.0f} req/s   p50 {f['P50'] / 1000:6.2f} ms"
        f"   p99 {f['P99'] / 1000:6.2f} ms   errors {int(f['ERR'])}{cpu}"
    )


def _count_human_selections(data_dir: Path) -> tuple[int, int]:
    import sqlite3

    with sqlite3.connect(data_dir / "deixis.db") as db:
        rows, distinct = db.execute(
            "SELECT COUNT(*), COUNT(DISTINCT client_id) FROM selections WHERE synthetic = 0"
        ).fetchone()
    return int(rows), int(distinct)


def _identify_vs_trivial(base: str, seconds: int, label: str, pid: int) -> dict[str, Any]:
    env_id = _request(f"{base}/api/environments")[0]["id"]
    identify_body = json.dumps({"description": "green left", "environment_id": env_id})
    scripts = {
        "trivial": (f"{base}/bench/trivial", _POST_LUA.format(body=identify_body)),
        "identify": (f"{base}/identify", _POST_LUA.format(body=identify_body)),
    }
    for url, script in scripts.values():  # warm-up
        _wrk(url, script, 1)
    rounds: dict[str, list[dict[str, float]]] = {"trivial": [], "identify": []}
    for _ in range(2):  # interleaved, so a busy moment of the machine hits both alike
        for name, (url, script) in scripts.items():
            rounds[name].append(_wrk(url, script, seconds, pid))
    trivial = max(rounds["trivial"], key=lambda f: f["RPS"])
    identify = max(rounds["identify"], key=lambda f: f["RPS"])
    ratio = identify["RPS"] / trivial["RPS"]
    _print("trivial async POST (best of 2)", trivial)
    _print(f"POST /identify {env_id}, {label}", identify)
    print(
        f"   identify / trivial throughput: {ratio:.2f} (target >= 0.70; p99 target < 15 ms)"
        f"; load average {_load()}"
    )
    return {"trivial": trivial, "identify": identify, "identify_to_trivial": ratio}


def _submits(base: str, data_dir: Path, seconds: int, pid: int) -> dict[str, Any]:
    tokens = [
        _request(f"{base}/api/players", {"display_name": f"bench {i}"})["token"]
        for i in range(N_PLAYERS)
    ]
    task_id = _request(f"{base}/api/tasks/next", headers={"X-Player-Token": tokens[0]})["task_id"]
    before, _ = _count_human_selections(data_dir)
    script = _SUBMIT_LUA.format(task_id=task_id, tokens=", ".join(f'"{t}"' for t in tokens))
    submit = _wrk(f"{base}/api/selections", script, seconds, pid)
    time.sleep(0.5)  # let in-flight requests finish
    rows, distinct = _count_human_selections(data_dir)
    rows -= before
    distinct -= before
    lost = max(0, int(submit["CREATED"]) - rows)
    _print(f"POST /api/selections ({N_PLAYERS} players)", submit)
    print(
        f"   acknowledged {int(submit['CREATED'])}, stored {rows} (distinct client ids "
        f"{distinct}): lost {lost}, duplicated {rows - distinct} (target >= 1000/s)"
        f"; load average {_load()}"
    )
    return {"submit": submit, "stored": rows, "lost": lost, "duplicated": rows - distinct}


async def _asgi_post(app: Any, path: str, body: bytes) -> int:
    """One POST straight through the ASGI app (no sockets), returning the status."""
    scope = {
        "type": "http",
        "method": "POST",
        "path": path,
        "raw_path": path.encode(),
        "query_string": b"",
        "http_version": "1.1",
        "scheme": "http",
        "root_path": "",
        "server": ("127.0.0.1", 80),
        "client": ("127.0.0.1", 1),
        "headers": [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body)).encode()),
        ],
    }
    messages = [{"type": "http.request", "body": body, "more_body": False}]
    statuses: list[int] = []

    async def receive() -> dict[str, Any]:
        return messages.pop() if messages else {"type": "http.disconnect"}

    async def send(message: dict[str, Any]) -> None:
        if message["type"] == "http.response.start":
            statuses.append(message["status"])

    await app(scope, receive, send)
    return statuses[0]


def _in_process(data_dir: Path, n: int) -> dict[str, float]:
    """Per-request time of trivial vs /identify through the app itself, without the network.

    Sequential and interleaved, so it shows the app's own cost even on a busy machine.
    """
    import asyncio
    import statistics

    from backend.api.main import create_app
    from backend.services.bootstrap import start_services
    from backend.settings import Settings

    settings = Settings(data_dir=data_dir, seed_source="fixture", identify_cache_size=0)
    services = start_services(settings, say=lambda _m: None)
    app = create_app(settings, services=services)

    @app.post("/bench/trivial")
    async def trivial(body: dict[str, object]) -> dict[str, bool]:
        return {"ok": True}

    env_id = sorted(services.catalog.environments)[0]
    body = json.dumps({"description": "green left", "environment_id": env_id}).encode()
    timings: dict[str, list[float]] = {"/bench/trivial": [], "/identify": []}

    async def measure() -> None:
        async with app.router.lifespan_context(app):
            for _ in range(5):
                for path, samples in timings.items():
                    start = time.perf_counter()
                    for _ in range(n):
                        assert await _asgi_post(app, path, body) == 200
                    samples.append((time.perf_counter() - start) / n * 1e6)

    asyncio.run(measure())
    services.close()
    trivial_us = statistics.median(timings["/bench/trivial"])
    identify_us = statistics.median(timings["/identify"])
    print(
        f"   in-process, no sockets: trivial {trivial_us:.0f} us, /identify {identify_us:.0f} us"
        f" per request (median of 5 x {n}; ratio {trivial_us / identify_us:.2f})"
    )
    return {"trivial_us": trivial_us, "identify_us": identify_us}


def run(quick: bool) -> dict[str, Any]:
    """Load the identify, trivial and submit endpoints; print and return the figures."""
    if shutil.which("wrk") is None:
        print("   wrk is not installed (apt-get install wrk); skipping the API benchmark")
        return {"skipped": "wrk missing"}
    seconds = 3 if quick else 10
    data_dir = Path(tempfile.mkdtemp(prefix="deixis-bench-api-"))
    seed = "fixture" if quick else "auto"
    results: dict[str, Any] = {"load_average_at_start": os.getloadavg()[0]}
    print(f"   load average at the start: {_load()} (on {os.cpu_count()} cores)")
    try:
        results["in_process"] = _in_process(data_dir / "in-process", 300 if quick else 2000)
        for label, cache_size in (("computed every time", 0), ("answer cache on", 4096)):
            port = _free_port()
            base = f"http://127.0.0.1:{port}"
            server = _start_server(data_dir, port, seed, cache_size)
            try:
                results[label] = _identify_vs_trivial(base, seconds, label, server.pid)
                if cache_size == 0:
                    results["submits"] = _submits(base, data_dir, seconds, server.pid)
            finally:
                server.terminate()
                server.wait(timeout=30)
    finally:
        shutil.rmtree(data_dir, ignore_errors=True)
    return results
