"""GET /api/environments, /api/environments/{id}, /api/environments/{id}/image.png."""

from __future__ import annotations

import cv2
import numpy as np
from fastapi.testclient import TestClient

from backend.api import errors
from backend.services.bootstrap import Services


def test_list_and_get(client: TestClient, services: Services) -> None:
    listed = client.get("/api/environments").json()
    assert [e["id"] for e in listed] == sorted(services.catalog.environments)
    first = listed[0]
    assert first["n_objects"] == len(services.catalog.environments[first["id"]].object_ids)
    detail = client.get(f"/api/environments/{first['id']}").json()
    assert detail["image_url"] == first["image_url"]
    assert [o["id"] for o in detail["objects"]] == list(
        services.catalog.environments[first["id"]].object_ids
    )


def test_image_is_the_stored_png_of_the_stated_size(client: TestClient) -> None:
    env = client.get("/api/environments/fx1").json()
    response = client.get(env["image_url"])
    assert response.status_code == 200
    assert response.headers["content-type"] == "image/png"
    image = cv2.imdecode(np.frombuffer(response.content, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape[:2] == (env["image_height"], env["image_width"])


def test_outline_encloses_the_objects_pixels(client: TestClient, services: Services) -> None:
    env = client.get("/api/environments/fx1").json()
    outline = np.asarray(env["objects"][0]["outline"], dtype=np.float32)
    features = services.catalog.environments["fx1"].environment.features
    centre = (features[0, 0] * env["image_width"], features[0, 1] * env["image_height"])
    assert cv2.pointPolygonTest(outline, centre, False) > 0


def test_unknown_environment_is_404(client: TestClient) -> None:
    response = client.get("/api/environments/nope")
    assert response.status_code == 404
    assert response.json()["detail"] == errors.ENVIRONMENT_NOT_FOUND.format(id="nope")
    assert client.get("/api/environments/nope/image.png").status_code == 404
    assert client.get("/api/environments/..%2F..%2Fetc%2Fpasswd/image.png").status_code in (
        404,
        422,
    )
