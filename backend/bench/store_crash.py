"""Crash safety of the store: kill -9 the server during a submit load, restart, check.

Each trial starts the real app (uvicorn, SQLite in WAL mode) on a loopback port, lets ``wrk``
submit selections from 10 players over 32 connections, kills the server with SIGKILL at a
random moment, then checks ``PRAGMA integrity_check``, that every acknowledged (201) submit is
stored (lost = acknowledged - stored, when positive), that no client id is stored twice, and
that the server starts again on the same data.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import sqlite3
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from backend.bench.api import _SUBMIT_LUA, _free_port, _request, _start_server


def _trial(data_dir: Path, kill_after: float) -> dict[str, Any]:
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    server = _start_server(data_dir, port, "fixture", 0)
    tokens = [
        _request(f"{base}/api/players", {"display_name": f"c{i}"})["token"] for i in range(10)
    ]
    task_id = _request(f"{base}/api/tasks/next", headers={"X-Player-Token": tokens[0]})["task_id"]
    script = data_dir / "submit.lua"
    script.write_text(
        _SUBMIT_LUA.format(task_id=task_id, tokens=", ".join(f'"{t}"' for t in tokens))
    )
    db_path = data_dir / "deixis.db"
    with sqlite3.connect(db_path) as db:
        before = db.execute("SELECT COUNT(*) FROM selections WHERE synthetic = 0").fetchone()[0]
    wrk = subprocess.Popen(
        [
            "wrk",
            "-t2",
            "-c32",
            f"-d{int(kill_after) + 3}s",
            "-s",
            str(script),
            f"{base}/api/selections",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    time.sleep(kill_after)
    os.kill(server.pid, signal.SIGKILL)
    server.wait()
    output = wrk.communicate()[0]
    if "CREATED" not in output:
        raise RuntimeError(f"wrk printed no figures:\n{output}")
    acknowledged = int(
        float(next(line.split()[1] for line in output.splitlines() if line.startswith("CREATED")))
    )
    with sqlite3.connect(db_path) as db:
        integrity = db.execute("PRAGMA integrity_check").fetchone()[0]
        rows, distinct = db.execute(
            "SELECT COUNT(*), COUNT(DISTINCT client_id) FROM selections WHERE synthetic = 0"
        ).fetchone()
    restarted = _start_server(data_dir, port, "fixture", 0)
    healthy = _request(f"{base}/health")["status"] == "ok"
    restarted.terminate()
    restarted.wait(timeout=30)
    stored = rows - before
    return {
        "kill_after_s": round(kill_after, 2),
        "acknowledged": acknowledged,
        "stored": stored,
        "lost": max(0, acknowledged - stored),
        "duplicated": rows - distinct,
        "integrity": integrity,
        "restarted": healthy,
    }


def run(quick: bool) -> dict[str, Any]:
    """Kill the server during submits ``2`` (quick) or ``5`` times; print each trial."""
    if shutil.which("wrk") is None:
        print("   wrk is not installed (apt-get install wrk); skipping")
        return {"skipped": "wrk missing"}
    rng = random.Random(7)
    data_dir = Path(tempfile.mkdtemp(prefix="deixis-bench-crash-"))
    trials = []
    try:
        for _ in range(2 if quick else 5):
            trial = _trial(data_dir, rng.uniform(1.5, 3.5))
            trials.append(trial)
            print(
                f"   killed after {trial['kill_after_s']:.2f} s: acknowledged "
                f"{trial['acknowledged']}, stored {trial['stored']}, lost {trial['lost']}, "
                f"duplicated {trial['duplicated']}, integrity {trial['integrity']}, "
                f"restart {'ok' if trial['restarted'] else 'FAILED'}"
            )
    finally:
        shutil.rmtree(data_dir, ignore_errors=True)
    return {"trials": trials}
