"""GET /health and GET /api/lexicon."""

from __future__ import annotations

from fastapi.testclient import TestClient

from backend.identification.lexicon import load_lexicon


def test_health_names_the_active_model(client: TestClient) -> None:
    body = client.get("/health").json()
    assert body["status"] == "ok"
    assert body["model_version"] == client.app.state.services.registry.version  # type: ignore[attr-defined]
    assert body["model_version"] is not None


def test_lexicon_lists_symbols_and_groups(client: TestClient) -> None:
    body = client.get("/api/lexicon").json()
    lexicon = load_lexicon()
    assert body["symbols"] == list(lexicon.symbols)
    assert body["groups"]["left"] == "horizontal"
    assert body["groups"]["green"] == "hue"
