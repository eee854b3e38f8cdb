"""docker-compose.yml and the Dockerfile: valid Compose, and the project's deployment rules.

The file is validated against the Compose Specification's JSON schema as vendored by
``check-jsonschema`` (``--builtin-schema vendor.compose-spec``; PyPI package check-jsonschema).
No Docker engine runs here, so the image is not built; the rules below check what a build and
``docker compose up`` depend on.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from backend.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker-compose.yml"
DOCKERFILE = ROOT / "Dockerfile"
DEPLOY_DOC = ROOT / "docs" / "deploy.md"
SERVICES = ("db", "backend", "demo")


def validate(path: Path) -> subprocess.CompletedProcess[str]:
    """Run check-jsonschema with the Compose Specification schema on ``path``."""
    if importlib.util.find_spec("check_jsonschema") is None:
        pytest.fail("the compose validator is missing: .venv/bin/pip install check-jsonschema")
    return subprocess.run(
        [sys.executable, "-m", "check_jsonschema", "--builtin-schema", "vendor.compose-spec",
         str(path)],
        capture_output=True, text=True, timeout=120,
    )


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    """docker-compose.yml as data."""
    return yaml.safe_load(COMPOSE.read_text(encoding="utf-8"))


def test_compose_file_is_valid_against_the_compose_specification() -> None:
    """check-jsonschema accepts docker-compose.yml."""
    result = validate(COMPOSE)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.parametrize(
    ("mutation", "wrong"),
    [
        (lambda c: c["services"]["backend"]["deploy"].update(replicas=[2]), "replicas"),
        (lambda c: c["services"]["db"].update(healthchek={"test": "true"}), "healthchek"),
    ],
)
def test_validator_rejects_a_broken_compose_file(
    compose: dict[str, Any], tmp_path: Path, mutation: Any, wrong: str
) -> None:
    """The same validator refuses a wrong type and a misspelt key (it really checks)."""
    broken = yaml.safe_load(yaml.safe_dump(compose))
    mutation(broken)
    path = tmp_path / "docker-compose.yml"
    path.write_text(yaml.safe_dump(broken), encoding="utf-8")
    result = validate(path)
    assert result.returncode != 0
    assert wrong in result.stdout + result.stderr


def test_services_each_have_a_healthcheck(compose: dict[str, Any]) -> None:
    """Exactly db, backend and demo, each with a healthcheck test command."""
    assert sorted(compose["services"]) == sorted(SERVICES)
    for name, service in compose["services"].items():
        assert service.get("healthcheck", {}).get("test"), f"{name} has no healthcheck"


def test_db_is_postgresql_on_a_named_volume(compose: dict[str, Any]) -> None:
    """PostgreSQL keeps its data directory on a declared named volume, checked by pg_isready."""
    db = compose["services"]["db"]
    assert db["image"].startswith("postgres:")
    volume, target = db["volumes"][0].split(":", 1)
    assert target == "/var/lib/postgresql/data" and volume in compose["volumes"]
    assert "pg_isready" in " ".join(db["healthcheck"]["test"])


def test_backend_runs_two_replicas_on_the_database(compose: dict[str, Any]) -> None:
    """Two replicas, after the database is healthy, all on its PostgreSQL URL and one token."""
    backend = compose["services"]["backend"]
    assert backend["deploy"]["replicas"] == 2
    assert backend["depends_on"]["db"]["condition"] == "service_healthy"
    environment = backend["environment"]
    url = environment["DEIXIS_DATABASE_URL"]
    assert re.fullmatch(r"postgresql\+psycopg://[^@]+@db:5432/\w+", url), url
    # Each replica would otherwise generate its own admin token on first start.
    assert environment["DEIXIS_ADMIN_TOKEN"].startswith("${DEIXIS_ADMIN_TOKEN:?")
    host_ports = published_ports(backend)
    assert len(host_ports) >= backend["deploy"]["replicas"], "one host port per replica"


def published_ports(service: dict[str, Any]) -> list[int]:
    """The host ports a service publishes ("8000-8001:8000" is 8000 and 8001)."""
    ports: list[int] = []
    for mapping in service.get("ports", []):
        host = str(mapping).rsplit(":", 1)[0]
        first, _, last = host.partition("-")
        ports += range(int(first), int(last or first) + 1)
    return ports


def container_port(service: dict[str, Any]) -> int:
    """The port the service's command listens on (its --port argument)."""
    command = service["command"]
    return int(command[command.index("--port") + 1])


@pytest.mark.parametrize("name", ["backend", "demo"])
def test_commands_are_real_deixis_commands_and_healthchecks_hit_their_port(
    compose: dict[str, Any], name: str
) -> None:
    """The command parses with the real CLI; healthcheck and published port use its --port."""
    service = compose["services"][name]
    assert service["command"][0] == "deixis"
    args = build_parser().parse_args(service["command"][1:])
    assert isinstance(args, argparse.Namespace) and args.host == "0.0.0.0"
    port = container_port(service)
    assert f"127.0.0.1:{port}/" in " ".join(service["healthcheck"]["test"])
    assert all(str(m).endswith(f":{port}") for m in service["ports"])


def test_backend_replicas_do_not_start_the_demo(compose: dict[str, Any]) -> None:
    """The demo is its own service; replicas started with the demo would fight over its port."""
    assert "--no-demo" in compose["services"]["backend"]["command"]
    assert compose["services"]["demo"]["command"][1] == "viewer"


def test_every_published_port_is_documented(compose: dict[str, Any]) -> None:
    """Each host port appears in the compose file's header and in docs/deploy.md."""
    header = COMPOSE.read_text(encoding="utf-8").split("\nname:", 1)[0]
    doc = DEPLOY_DOC.read_text(encoding="utf-8")
    for service in compose["services"].values():
        for port in published_ports(service):
            assert str(port) in header and str(port) in doc, port


def apt_packages(text: str) -> set[str]:
    """Packages named by `apt-get install` commands in a Dockerfile or shell script."""
    packages: set[str] = set()
    joined = text.replace("\\\n", " ")
    for match in re.finditer(r"apt-get install ([^&;\n]+)", joined):
        packages |= {w for w in shlex.split(match.group(1)) if not w.startswith(("-", '"'))}
    return packages


def script_libraries() -> set[str]:
    """The system libraries (lib*) scripts/install-system-deps.sh checks for and installs."""
    script = (ROOT / "scripts" / "install-system-deps.sh").read_text(encoding="utf-8")
    return {p for p in re.findall(r"need\+=\(([^)]+)\)", script) if p.startswith("lib")}


def test_dockerfile_installs_the_system_libraries_and_curl() -> None:
    """liblapack3 (and every library the setup script installs), curl for the healthchecks."""
    installed = apt_packages(DOCKERFILE.read_text(encoding="utf-8"))
    assert script_libraries() >= {"liblapack3"}
    assert script_libraries() | {"curl"} <= installed


def test_dockerfile_copies_what_the_installed_app_reads() -> None:
    """Every package pyproject installs, and frontend/ beside them (editable install)."""
    dockerfile = DOCKERFILE.read_text(encoding="utf-8")
    copied = set(re.findall(r"^COPY (\S+) ", dockerfile, flags=re.MULTILINE))
    assert {"backend", "annotation_db", "sim", "frontend"} <= copied
    # backend/api/routes/pages.py serves ../../../frontend: only an editable install keeps that.
    assert re.search(r"pip install (--\S+ )*-e \.", dockerfile)
    assert (ROOT / "backend" / "api" / "routes" / "pages.py").read_text().count(
        'parents[3] / "frontend"') == 1
