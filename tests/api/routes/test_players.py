"""POST /api/players."""

from __future__ import annotations

from fastapi.testclient import TestClient
from sqlalchemy import select

from annotation_db.models import Player
from annotation_db.queries import hash_token
from backend.services.bootstrap import Services


def test_new_player_gets_a_token_and_only_its_hash_is_stored(
    client: TestClient, services: Services
) -> None:
    response = client.post("/api/players", json={"display_name": "Ada"})
    assert response.status_code == 201
    body = response.json()
    assert body["display_name"] == "Ada"
    with services.factory() as session:
        player = session.get(Player, body["player_id"])
        assert player is not None
        assert player.token_hash == hash_token(body["token"])
        assert body["token"] not in {player.token_hash, player.id, player.display_name}


def test_anonymous_player(client: TestClient) -> None:
    assert client.post("/api/players", json={"display_name": None}).json()["display_name"] == (
        "anonymous"
    )
    assert client.post("/api/players").json()["display_name"] == "anonymous"


def test_display_name_loses_control_characters_but_keeps_html_for_the_frontend_to_escape(
    client: TestClient,
) -> None:
    name = "<b>Bo\x00b</b>\u200b\n x"
    assert client.post("/api/players", json={"display_name": name}).json()["display_name"] == (
        "<b>Bob</b> x"
    )


def test_too_long_display_name_is_refused_and_nothing_stored(
    client: TestClient, services: Services
) -> None:
    with services.factory() as session:
        before = len(session.scalars(select(Player)).all())
    response = client.post("/api/players", json={"display_name": "x" * 41})
    assert response.status_code == 422
    assert isinstance(response.json()["detail"], str)
    assert "display_name" in response.json()["detail"]
    with services.factory() as session:
        assert len(session.scalars(select(Player)).all()) == before


def test_unknown_fields_are_refused(client: TestClient) -> None:
    assert client.post("/api/players", json={"display_name": "a", "admin": True}).status_code == 422
