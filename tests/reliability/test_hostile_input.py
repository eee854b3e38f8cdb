"""Hostile input: each request gets a clear 4xx in the error format, and nothing is stored."""

from __future__ import annotations

import base64
import json
import struct
import zlib
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

SQL = "x'; DROP TABLE selections; --"
TRAVERSAL = "../../../etc/passwd"
SCRIPT = "<script>alert(1)</script>"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_declaring(width: int, height: int) -> bytes:
    """A tiny PNG whose header claims ``width`` x ``height`` pixels (a decompression bomb)."""
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    pixels = zlib.compress(b"\x00" * 64)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", header) + _chunk(b"IDAT", pixels)
            + _chunk(b"IEND", b""))


def b64(data: bytes) -> str:
    """Base64 text of ``data``."""
    return base64.b64encode(data).decode()


def nested(depth: int) -> str:
    """A JSON body whose scene is ``depth`` lists deep."""
    return '{"description": "left", "scene": {"blocks": ' + "[" * depth + "]" * depth + "}}"


def assert_refused(response: Any, status: int | tuple[int, ...]) -> None:
    """A 4xx of the expected status with a one-line ``detail`` a person can act on."""
    expected = (status,) if isinstance(status, int) else status
    assert response.status_code in expected, (response.status_code, response.text[:300])
    assert response.headers["content-type"].startswith("application/json")
    detail = response.json()["detail"]
    assert isinstance(detail, str) and 10 < len(detail) < 3000


@pytest.fixture
def task(client: TestClient, player: dict[str, str]) -> dict[str, Any]:
    """The player's first task."""
    return client.get("/api/tasks/next", headers=player).json()


def test_huge_bodies_are_413_before_the_app_reads_them(
    client: TestClient, player: dict[str, str], counts: Callable[[], dict[str, int]]
) -> None:
    before = counts()
    huge = b'{"description": "left", "image": "' + b"A" * (9 * 1024 * 1024) + b'"}'
    for path in ("/identify", "/api/selections", "/api/players", "/api/admin/import"):
        response = client.post(path, content=huge, headers={**player,
                                                             "content-type": "application/json"})
        assert_refused(response, 413)

    def chunks() -> Iterator[bytes]:  # no Content-Length: the limit counts as it reads
        yield b'{"description": "left", "image": "'
        for _ in range(100):
            yield b"A" * 100_000
        yield b'"}'

    response = client.post("/identify", content=chunks(),
                           headers={"content-type": "application/json"})
    assert_refused(response, 413)
    assert counts() == before


def test_deeply_nested_json_is_refused(
    client: TestClient, counts: Callable[[], dict[str, int]]
) -> None:
    before = counts()
    for depth in (100, 5_000, 100_000):
        response = client.post("/identify", content=nested(depth),
                               headers={"content-type": "application/json"})
        assert_refused(response, (400, 422))
    assert counts() == before


def test_images_that_are_not_images_or_are_bombs_are_422(
    client: TestClient, counts: Callable[[], dict[str, int]]
) -> None:
    before = counts()
    cases = {
        b64(b"\x89PNG\r\n\x1a\nthis is no png"): "decoded",
        b64(b"<svg xmlns='http://www.w3.org/2000/svg'/>"): "decoded",
        b64(png_declaring(5_000, 5_000)): "pixels",
        "%%%% not base64": "base64",
    }
    for image, words in cases.items():
        for extra in ({}, {"labels": image}, {"depth": image}):
            body = {"description": "left", "image": image, **extra}
            response = client.post("/identify", json=body)
            assert_refused(response, 422)
            assert words in response.json()["detail"], response.json()["detail"]
    assert counts() == before


@pytest.mark.parametrize("side", [50_000, 2**31 - 1])
def test_pngs_declaring_billions_of_pixels_are_422(
    client: TestClient, counts: Callable[[], dict[str, int]], side: int
) -> None:
    before = counts()
    response = client.post("/identify", json={"description": "left",
                                              "image": b64(png_declaring(side, side))})
    assert_refused(response, 422)
    assert "pixels" in response.json()["detail"]
    assert counts() == before


@pytest.mark.parametrize("number", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_nan_and_infinite_numbers_in_scenes_are_422(
    client: TestClient, counts: Callable[[], dict[str, int]], number: str
) -> None:
    before = counts()
    for field in ("size", "position", "yaw", "rgb"):
        block = {"id": "a", "color": "red", "size": [0.05, 0.05, 0.05], "position": [0.0, 0.0],
                 "yaw": 0.0}
        if field == "rgb":
            block.pop("color")
        value = [number, number, number] if field in ("size", "rgb") else number
        if field == "position":
            value = [number, number]
        block[field] = value
        text = json.dumps({"description": "left", "scene": {"blocks": [block]}})
        text = text.replace(f'"{number}"', number)
        for path, extra in (("/identify", {}), ("/describe", {"target": "a"})):
            body = text if not extra else text.replace('"description": "left"', '"target": "a"')
            response = client.post(path, content=body, headers={"content-type":
                                                                 "application/json"})
            if response.status_code == 404 and path == "/describe":
                continue  # no /describe route in this build
            assert_refused(response, 422)
    assert counts() == before


def test_unknown_symbols_are_422_with_the_lexicon(
    client: TestClient, counts: Callable[[], dict[str, int]]
) -> None:
    before = counts()
    environment = client.get("/api/environments").json()[0]["id"]
    for text in ("purple", "left " + SCRIPT, SQL, "left\x00right", "é" * 150):
        response = client.post("/identify", json={"description": text,
                                                  "environment_id": environment})
        assert_refused(response, 422)
        if response.json().get("lexicon") is not None:
            assert "left" in response.json()["lexicon"]
    assert counts() == before


def test_names_with_html_are_stored_as_typed_and_only_ever_served_as_json(
    client: TestClient, admin: dict[str, str], counts: Callable[[], dict[str, int]]
) -> None:
    before = counts()
    response = client.post("/api/players", json={"display_name": SCRIPT})
    assert response.status_code == 201
    assert response.json()["display_name"] == SCRIPT
    assert counts()["players"] == before["players"] + 1
    stats = client.get("/api/admin/stats", headers=admin)
    assert stats.headers["content-type"].startswith("application/json")
    for page in ("/", "/admin"):  # the pages are static: no stored text is rendered into them
        assert "alert(1)" not in client.get(page).text
    too_long = client.post("/api/players", json={"display_name": SCRIPT * 10})
    assert_refused(too_long, 422)
    assert counts()["players"] == before["players"] + 1


def test_sql_in_every_string_field_is_refused_and_the_tables_survive(
    client: TestClient,
    player: dict[str, str],
    admin: dict[str, str],
    task: dict[str, Any],
    counts: Callable[[], dict[str, int]],
) -> None:
    before = counts()
    obj = task["objects"][0]["id"]
    submits = [
        {"task_id": task["task_id"], "outcome": "selected", "selected": [SQL], "client_id":
         "sqlsql-1234"},
        {"task_id": task["task_id"], "outcome": "selected", "selected": [obj], "client_id": SQL},
        {"task_id": task["task_id"], "outcome": SQL, "client_id": "sqlsql-5678"},
        {"task_id": SQL, "outcome": "none", "client_id": "sqlsql-9012"},
    ]
    for body in submits:
        assert_refused(client.post("/api/selections", json=body, headers=player), 422)
    assert_refused(client.post("/identify", json={"description": "left", "environment_id": SQL}),
                   422)
    assert_refused(client.get(f"/api/environments/{SQL}"), (404, 422))
    assert_refused(client.get("/api/admin/export", params={"format": SQL}, headers=admin), 422)
    assert_refused(client.get("/api/tasks/next", headers={"X-Player-Token": SQL}), 401)
    assert_refused(client.get("/api/admin/stats", headers={"Authorization": f"Bearer {SQL}"}), 403)
    assert_refused(client.post("/api/admin/retrain", json={"include_synthetic": SQL},
                               headers=admin), 422)
    assert counts() == before
    name = client.post("/api/players", json={"display_name": SQL})
    assert name.status_code == 201 and name.json()["display_name"] == SQL  # stored as typed
    assert counts()["selections"] == before["selections"]


def test_path_traversal_in_file_like_fields_is_refused(
    client: TestClient, admin: dict[str, str], counts: Callable[[], dict[str, int]]
) -> None:
    before = counts()
    for path in (
        f"/api/environments/{TRAVERSAL}/image.png",
        "/api/environments/..%2F..%2F..%2Fetc%2Fpasswd/image.png",
        "/api/environments/%2e%2e/image.png",
        "/static/../../../etc/passwd",
        "/static/..%2F..%2F..%2Fetc%2Fpasswd",
        "/static/%2e%2e/%2e%2e/backend/settings.py",
    ):
        response = client.get(path)
        assert response.status_code in (404, 422), (path, response.status_code)
        assert "root:" not in response.text and "BaseSettings" not in response.text
    assert_refused(client.post("/identify", json={"description": "left",
                                                  "environment_id": TRAVERSAL}), 422)
    for fmt in (TRAVERSAL, "jsonl/../../etc/passwd", "csv%00"):
        assert_refused(client.get("/api/admin/export", params={"format": fmt}, headers=admin), 422)
    assert counts() == before


def test_import_of_hostile_lines_stores_nothing(
    client: TestClient, admin: dict[str, str], counts: Callable[[], dict[str, int]]
) -> None:
    before = counts()
    exported = client.get("/api/admin/export", headers=admin).text.splitlines()
    good = json.loads(exported[0])
    bad_lines = [
        {**good, "client_id": "imp-" + "a" * 20, "selected": [SQL]},
        {**good, "client_id": "imp-" + "b" * 20, "environment_id": TRAVERSAL},
        "not json at all",
    ]
    for bad in bad_lines:
        text = bad if isinstance(bad, str) else json.dumps(bad)
        fresh = {**good, "client_id": "imp-fresh-0001"}
        body = json.dumps(fresh) + "\n" + text + "\n"
        response = client.post("/api/admin/import", content=body, headers=admin)
        assert_refused(response, (400, 422))
    assert counts() == before


def test_import_refuses_client_ids_the_api_refuses(
    client: TestClient, admin: dict[str, str], counts: Callable[[], dict[str, int]]
) -> None:
    before = counts()
    good = json.loads(client.get("/api/admin/export", headers=admin).text.splitlines()[0])
    response = client.post("/api/admin/import", content=json.dumps({**good, "client_id": SQL}),
                           headers=admin)
    assert_refused(response, (400, 422))
    assert counts() == before
