"""Retraining with two replicas: each job runs once, both serve the new model without restart."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import httpx

from backend.api.main import MODEL_POLL_SECONDS
from backend.bench.reliability import LiveServer

JOB_TIMEOUT_SECONDS = 90.0
#: The registry polls every MODEL_POLL_SECONDS; allow for a loaded 2-core machine on top.
PICKUP_SLACK_SECONDS = 3.0


def request_retrain_on_both(servers: list[LiveServer]) -> list[int]:
    """POST /api/admin/retrain to every replica at the same moment; the job ids."""
    barrier = threading.Barrier(len(servers))

    def request(server: LiveServer) -> int:
        with httpx.Client(base_url=server.url, timeout=30) as client:
            client.get("/health")
            barrier.wait()
            response = client.post("/api/admin/retrain", headers=server.admin_headers())
        assert response.status_code == 202, response.text
        return int(response.json()["job_id"])

    with ThreadPoolExecutor(len(servers)) as pool:
        return list(pool.map(request, servers))


def wait_for_jobs(server: LiveServer, job_ids: list[int]) -> dict[int, dict[str, object]]:
    """Poll the jobs on ``server`` until none is queued or running; their last states."""
    deadline = time.monotonic() + JOB_TIMEOUT_SECONDS
    with httpx.Client(base_url=server.url, timeout=30, headers=server.admin_headers()) as client:
        while time.monotonic() < deadline:
            jobs = {j: client.get(f"/api/admin/retrain/{j}").json() for j in job_ids}
            if all(job["state"] in ("done", "failed") for job in jobs.values()):
                return jobs
            time.sleep(0.2)
    raise AssertionError(f"retrain jobs {job_ids} not finished in {JOB_TIMEOUT_SECONDS:.0f} s")


def seconds_until_serving(server: LiveServer, version: str, timeout: float) -> float:
    """How long until ``server``'s /health names ``version`` (AssertionError after timeout)."""
    start = time.monotonic()
    while (waited := time.monotonic() - start) < timeout:
        if httpx.get(f"{server.url}/health", timeout=10).json()["model_version"] == version:
            return waited
        time.sleep(0.1)
    raise AssertionError(f"{server.url} did not serve {version} within {timeout:.0f} s")


def identify_version(server: LiveServer) -> str:
    """The model version that answered one /identify on ``server``."""
    environment = httpx.get(f"{server.url}/api/environments", timeout=10).json()[0]["id"]
    symbol = httpx.get(f"{server.url}/api/lexicon", timeout=10).json()["symbols"][0]
    response = httpx.post(f"{server.url}/identify", timeout=30,
                          json={"description": symbol, "environment_id": environment})
    assert response.status_code == 200, response.text
    return str(response.json()["model_version"])


def test_retrain_requested_on_both_replicas_runs_once_and_both_serve_it(
    two_replicas: list[LiveServer], scalar: Callable[[str], object]
) -> None:
    """Two jobs (one per replica): each claimed by one process; both replicas swap it in."""
    versions_before = int(str(scalar("SELECT count(*) FROM model_versions")))
    old = {httpx.get(f"{s.url}/health", timeout=10).json()["model_version"] for s in two_replicas}
    job_ids = request_retrain_on_both(two_replicas)
    jobs = wait_for_jobs(two_replicas[1], job_ids)
    assert [job["state"] for job in jobs.values()] == ["done", "done"], jobs
    made = [str(job["model_version"]) for job in jobs.values()]
    # Each job ran exactly once: one new version per job, none twice.
    assert scalar("SELECT count(*) FROM model_versions") == versions_before + len(job_ids)
    assert len(set(made)) == len(job_ids) and not set(made) & old
    active = str(scalar("SELECT version FROM model_versions WHERE active"))
    assert scalar("SELECT count(*) FROM model_versions WHERE active") == 1
    assert active in made  # the job that finished last (the two may run at the same time)
    limit = MODEL_POLL_SECONDS + PICKUP_SLACK_SECONDS
    waits = [seconds_until_serving(s, active, limit) for s in two_replicas]
    print(f"\nboth replicas served {active} {max(waits):.1f} s after the last job finished "
          f"(poll interval {MODEL_POLL_SECONDS:.0f} s)")
    assert [identify_version(s) for s in two_replicas] == [active, active]
