"""POST /identify: stored environments, images (label masks, 2D segmentation), scenes, errors."""

from __future__ import annotations

import base64

import cv2
import numpy as np
from fastapi.testclient import TestClient

from backend.api import errors
from backend.api.schemas import IdentifyResponse
from backend.identification.lexicon import load_lexicon
from backend.services.bootstrap import Services


def png_base64(image: np.ndarray) -> str:
    ok, buffer = cv2.imencode(".png", image)
    assert ok
    return base64.b64encode(buffer.tobytes()).decode()


def test_stored_environment_gives_probabilities_contributions_and_version(
    client: TestClient, services: Services
) -> None:
    response = client.post(
        "/identify", json={"description": "Green, left", "environment_id": "fx1"}
    )
    assert response.status_code == 200
    body = response.json()
    IdentifyResponse.model_validate(body)  # the documented response model
    env = services.catalog.environments["fx1"].environment
    assert [o["id"] for o in body["objects"]] == list(env.object_ids)
    probabilities = np.array([o["probability"] for o in body["objects"]])
    np.testing.assert_allclose(probabilities.sum(), 1.0)
    served = services.registry.current
    assert served is not None and body["model_version"] == served.version
    np.testing.assert_allclose(probabilities, served.model.predict_proba(env, ("green", "left")))
    assert all(set(o["contributions"]) == {"green", "left"} for o in body["objects"])
    # fx1 is red, green, blue from left to right: 'green' means the middle block
    assert body["objects"][int(np.argmax(probabilities))]["id"] == "b"


def test_unknown_symbol_is_422_with_the_lexicon_listed(client: TestClient) -> None:
    response = client.post("/identify", json={"description": "grene left", "environment_id": "fx1"})
    assert response.status_code == 422
    body = response.json()
    assert body["detail"].startswith(errors.UNKNOWN_SYMBOL_PREFIX)
    assert "'green'" in body["detail"]
    symbols = load_lexicon().symbols
    assert all(s in body["detail"] for s in symbols)
    assert body["lexicon"] == list(symbols)


def test_unknown_environment_is_422(client: TestClient) -> None:
    response = client.post("/identify", json={"description": "left", "environment_id": "zz"})
    assert response.status_code == 422
    assert response.json()["detail"] == errors.ENVIRONMENT_NOT_FOUND.format(id="zz")


def test_exactly_one_source(client: TestClient) -> None:
    for body in (
        {"description": "left"},
        {"description": "left", "environment_id": "fx1", "image": "AAAA"},
    ):
        response = client.post("/identify", json=body)
        assert response.status_code == 422
        assert errors.IDENTIFY_ONE_SOURCE in response.json()["detail"]


def _three_blocks() -> tuple[np.ndarray, np.ndarray]:
    """A BGR image with red, green, blue squares left to right, and its label mask."""
    image = np.full((120, 200, 3), 160, np.uint8)
    labels = np.zeros((120, 200), np.uint8)
    for index, (x, colour) in enumerate([(20, (0, 0, 200)), (85, (0, 160, 0)), (150, (200, 0, 0))]):
        image[40:80, x : x + 30] = colour
        labels[40:80, x : x + 30] = index + 1
    return image, labels


def test_image_with_label_mask(client: TestClient) -> None:
    image, labels = _three_blocks()
    response = client.post(
        "/identify",
        json={"description": "blue", "image": png_base64(image), "labels": png_base64(labels)},
    )
    assert response.status_code == 200, response.text
    objects = response.json()["objects"]
    assert [o["id"] for o in objects] == ["o1", "o2", "o3"]
    assert max(objects, key=lambda o: o["probability"])["id"] == "o3"


def test_image_without_labels_is_segmented_in_2d(client: TestClient) -> None:
    image, _ = _three_blocks()
    response = client.post("/identify", json={"description": "red", "image": png_base64(image)})
    assert response.status_code == 200, response.text
    objects = response.json()["objects"]
    assert len(objects) == 3
    assert max(objects, key=lambda o: o["probability"])["id"] == "o1"  # leftmost is red


def test_bad_images_are_422(client: TestClient) -> None:
    cases = {
        "not base64 at all!": "not valid base64",
        base64.b64encode(b"GIF89a not really").decode(): "cannot be decoded",
        png_base64(np.full((50, 50, 3), 160, np.uint8)): "no objects found",
    }
    for image, message in cases.items():
        response = client.post("/identify", json={"description": "left", "image": image})
        assert response.status_code == 422
        assert message in response.json()["detail"]


def test_decompression_bomb_is_refused_before_decoding(client: TestClient) -> None:
    huge = np.zeros((5000, 5000), np.uint8)  # 25 Mpx of zeros compresses to a few kB
    response = client.post("/identify", json={"description": "left", "image": png_base64(huge)})
    assert response.status_code == 422
    assert "pixels are accepted" in response.json()["detail"]


def test_invalid_scene_is_422(client: TestClient) -> None:
    scene = {
        "blocks": [
            {"id": "a", "color": "red", "size": [0.05, 0.05, float("nan")], "position": [0, 0]}
        ]
    }
    response = client.post(
        "/identify", content=_json_with_nan(scene), headers={"content-type": "application/json"}
    )
    assert response.status_code == 422
    response = client.post("/identify", json={"description": "left", "scene": {"blocks": []}})
    assert response.status_code == 422
    assert "invalid scene" in response.json()["detail"]


def _json_with_nan(scene: dict) -> str:
    import json

    return json.dumps({"description": "left", "scene": scene})


def test_scene_is_rendered_and_its_blocks_identified(client: TestClient) -> None:
    scene = {
        "blocks": [
            {"id": "r", "color": "red", "size": [0.05, 0.05, 0.05], "position": [-0.15, 0.0]},
            {"id": "g", "color": "green", "size": [0.05, 0.05, 0.05], "position": [0.0, 0.0]},
            {"id": "b", "color": "blue", "size": [0.05, 0.05, 0.05], "position": [0.15, 0.0]},
        ]
    }
    response = client.post("/identify", json={"description": "green", "scene": scene})
    assert response.status_code == 200, response.text
    objects = response.json()["objects"]
    assert sorted(o["id"] for o in objects) == ["b", "g", "r"]
    assert max(objects, key=lambda o: o["probability"])["id"] == "g"


def _png_declaring(width: int, height: int) -> bytes:
    """A PNG whose header claims ``width`` x ``height`` pixels (and holds no image data)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IEND", b"")


def test_png_declaring_billions_of_pixels_is_422(client: TestClient) -> None:
    for side in (50_000, 2**31 - 1):
        image = base64.b64encode(_png_declaring(side, side)).decode()
        response = client.post("/identify", json={"description": "left", "image": image})
        assert response.status_code == 422
        assert "pixels are accepted" in response.json()["detail"]


def test_pragmatic_listener_is_selectable_and_differs_from_the_literal_one(
    client: TestClient, services: Services
) -> None:
    from backend.identification.pragmatics import pragmatic_proba

    body = {"description": "left", "environment_id": "fx1"}
    literal = client.post("/identify", json=body).json()
    pragmatic = client.post("/identify", json={**body, "listener": "pragmatic"}).json()
    served = services.registry.current
    assert served is not None
    env = services.catalog.environments["fx1"].environment
    p_literal = np.array([o["probability"] for o in literal["objects"]])
    p_pragmatic = np.array([o["probability"] for o in pragmatic["objects"]])
    np.testing.assert_allclose(p_pragmatic, pragmatic_proba(served.model, env, ("left",)))
    np.testing.assert_allclose(p_pragmatic.sum(), 1.0)
    assert not np.allclose(p_literal, p_pragmatic)  # answers are cached per listener too
    bad = client.post("/identify", json={**body, "listener": "telepathic"})
    assert bad.status_code == 422
