"""POST /identify: stored environments, images (label masks, 2D segmentation), scenes, errors."""

from __future__ import annotations

import base64

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.api import errors
from backend.api.schemas import IdentifyRequest, IdentifyResponse
from backend.identification.dataset import Dataset
from backend.identification.lexicon import load_lexicon
from backend.identification.model import IdentificationModel
from backend.identification.pragmatics import pragmatic_proba
from backend.identification.synthetic import random_relational_dataset
from backend.services.bootstrap import Services
from backend.services.identify import score, score_objects, symbol_table
from backend.services.registry import ServedModel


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


# ----------------------------------------------------------------------------- one pass


@pytest.fixture(scope="module")
def relational() -> tuple[ServedModel, Dataset]:
    """A model fitted on synthetic relational identifications, served, and its data."""
    data = random_relational_dataset(np.random.default_rng(5), 10)
    return ServedModel("rel", IdentificationModel().fit(data)), data


def test_a_word_in_referent_and_landmark_is_one_term_and_scores_are_the_models(
    relational: tuple[ServedModel, Dataset],
) -> None:
    served, data = relational
    env = data.environments["rel_0"]
    symbols = served.parse("red next_to red")
    assert symbols == ("red", "next_to", "red")  # the word is there twice
    scores = score(served, env, symbols)
    assert scores.terms == ("red", "next_to")  # ... but one term: the referent's
    explained = served.model.explain(env, "red next_to red")
    contributions = np.array(scores.contributions)
    np.testing.assert_allclose(contributions[:, 0], explained["red"])
    np.testing.assert_allclose(contributions[:, 1], explained["next_to"])
    expected = served.model.predict_proba(env, "red next_to red")
    np.testing.assert_allclose(scores.probabilities, expected, atol=1e-12)
    # Counting 'red' twice, as summing over the words did, gives other probabilities.
    twice = explained["red"] * 2 + explained["next_to"]
    wrong = np.exp(twice - twice.max()) / np.exp(twice - twice.max()).sum()
    assert not np.allclose(wrong, expected, atol=1e-6)


def test_summed_symbol_table_equals_the_model_for_every_stored_description(
    services: Services,
) -> None:
    served = services.registry.current
    assert served is not None
    checked = 0
    for task in services.catalog.tasks.values():
        env = services.catalog.environments[task.environment_id].environment
        symbols = served.parse(" ".join(task.symbols))
        for listener in ("literal", "pragmatic"):
            ranked = score_objects(served, env, symbols, listener)
            reference = (
                served.model.predict_proba(env, symbols)
                if listener == "literal"
                else pragmatic_proba(served.model, env, symbols)
            )
            np.testing.assert_allclose([r.probability for r in ranked], reference, atol=1e-12)
        explained = served.model.explain(env, symbols)
        for s in symbols:
            np.testing.assert_allclose([r.contributions[s] for r in ranked], explained[s])
        checked += 1
    assert checked == len(services.catalog.tasks) > 20


def test_each_model_version_scores_with_its_own_symbol_table(
    relational: tuple[ServedModel, Dataset],
) -> None:
    served, data = relational
    env = data.environments["rel_1"]
    other = ServedModel("rel-l2", IdentificationModel(l2=50.0).fit(data))
    assert symbol_table(served, env) is symbol_table(served, env)  # computed once per version
    assert symbol_table(other, env) is not symbol_table(served, env)
    for model in (served, other):
        np.testing.assert_allclose(
            score(model, env, ("red", "left")).probabilities,
            model.model.predict_proba(env, ("red", "left")),
            atol=1e-12,
        )
    assert not np.allclose(
        score(served, env, ("red", "left")).probabilities,
        score(other, env, ("red", "left")).probabilities,
    )


@pytest.mark.parametrize(
    ("content", "headers", "problem"),
    [
        (b"", {}, "body: Field required"),
        (b'{"description": "left",', {"content-type": "application/json"}, "Invalid JSON"),
        (
            b'{"description": "left", "environment_id": "fx1"}',
            {"content-type": "text/plain"},
            "valid dictionary",
        ),
        (b"[1, 2]", {"content-type": "application/json"}, "body: Input should be an object"),
        (
            b'{"description": "left", "environment_id": "fx1", "extra": 1}',
            {"content-type": "application/json"},
            "extra: Extra inputs are not permitted",
        ),
        (
            b'{"description": "", "environment_id": "fx1"}',
            {"content-type": "application/json"},
            "description: String should have at least 1",
        ),
    ],
)
def test_bodies_that_are_not_an_identify_request_are_one_line_422s(
    client: TestClient, content: bytes, headers: dict[str, str], problem: str
) -> None:
    response = client.post("/identify", content=content, headers=headers)
    assert response.status_code == 422
    detail = response.json()["detail"]
    assert detail.startswith("invalid request: ") and problem in detail and "\n" not in detail


def test_body_without_a_content_type_is_read_as_json(client: TestClient) -> None:
    response = client.post("/identify", content=b'{"description": "left", "environment_id": "fx1"}')
    assert response.status_code == 200, response.text
    assert [o["id"] for o in response.json()["objects"]] == ["a", "b", "c"]


def test_openapi_documents_the_identify_request_body(client: TestClient) -> None:
    operation = client.get("/openapi.json").json()["paths"]["/identify"]["post"]
    body = operation["requestBody"]
    assert body["required"] is True
    schema = body["content"]["application/json"]["schema"]
    assert schema["title"] == "IdentifyRequest" and schema["required"] == ["description"]
    assert set(schema["properties"]) == set(IdentifyRequest.model_fields)
    assert schema["additionalProperties"] is False
