"""schemathesis against the live server's OpenAPI schema: every operation, no 5xx, no answer
outside the documented schema."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
)

from backend.api.main import create_app
from backend.bench.reliability import LiveServer
from backend.settings import Settings

from .conftest import ADMIN_TOKEN

EXAMPLES_PER_OPERATION = 12
CHECKS = [not_a_server_error, response_schema_conformance, content_type_conformance]


@pytest.fixture(scope="module")
def fuzzed_server(seeded_template: Path, tmp_path_factory: pytest.TempPathFactory
                  ) -> Iterator[LiveServer]:
    """One live server for the whole module (player creation unlimited by address here)."""
    data_dir = tmp_path_factory.mktemp("fuzz") / "data"
    shutil.copytree(seeded_template, data_dir)
    server = LiveServer(data_dir, ADMIN_TOKEN).start()
    assert httpx.get(f"{server.url}/openapi.json", timeout=30).json() == _app_schema()
    yield server
    server.stop()
    # uvicorn logs this line with the traceback of any unhandled error (a 500)
    assert "Exception in ASGI application" not in server.log_text(), server.log_text()[-4000:]


@pytest.fixture(scope="module")
def auth_headers(fuzzed_server: LiveServer) -> dict[str, str]:
    """Valid admin and player credentials, so the fuzzer reaches past the token checks."""
    token = httpx.post(f"{fuzzed_server.url}/api/players", json={}, timeout=30).json()["token"]
    return {"Authorization": f"Bearer {ADMIN_TOKEN}", "X-Player-Token": token}


def _app_schema() -> dict[str, Any]:
    """The app's OpenAPI schema, the one /openapi.json serves (made without starting services)."""
    app = create_app(Settings(data_dir=Path(tempfile.gettempdir()) / "deixis-unused"))
    return app.openapi()


schema = schemathesis.openapi.from_dict(_app_schema())


@pytest.mark.slow
@schema.parametrize()
@settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_every_operation_answers_within_its_schema(
    case: schemathesis.Case, fuzzed_server: LiveServer, auth_headers: dict[str, str]
) -> None:
    case.call_and_validate(base_url=fuzzed_server.url, headers=auth_headers, checks=CHECKS,
                           timeout=60)


@pytest.mark.slow
def test_stateful_sequences_of_calls_answer_within_the_schema(
    fuzzed_server: LiveServer, auth_headers: dict[str, str]
) -> None:
    base = schema.as_state_machine()
    calls: list[str] = []

    class Workflow(base):  # type: ignore[misc, valid-type]
        def get_call_kwargs(self, case: schemathesis.Case) -> dict[str, Any]:
            return {"base_url": fuzzed_server.url, "headers": auth_headers, "timeout": 60}

        def validate_response(self, response: Any, case: schemathesis.Case,
                              additional_checks: Any = None, **kwargs: Any) -> None:
            calls.append(f"{case.method} {case.path}")
            case.validate_response(response, checks=CHECKS)

    Workflow.run(settings=settings(max_examples=8, stateful_step_count=6, deadline=None,
                                   derandomize=True, suppress_health_check=list(HealthCheck)))
    print(f"stateful: {len(calls)} calls over {len(set(calls))} operations")
    assert len(set(calls)) >= 3
