"""The frontend's pure modules, run as ES modules in Chromium (hit-testing, Table I layout)."""

from __future__ import annotations

from typing import Any

import pytest

pytestmark = pytest.mark.browser

SQUARE = [[0, 0], [100, 0], [100, 100], [0, 100]]
INNER = [[40, 40], [60, 40], [60, 60], [40, 60]]
FAR = [[200, 0], [220, 0], [220, 20], [200, 20]]


def run_module(page: Any, server: Any, module: str, script: str, arg: Any) -> Any:
    """Import /static/js/<module> in the page and evaluate script(module, arg)."""
    page.goto(server.url + "/")
    return page.evaluate(
        f"async (arg) => {{ const m = await import('/static/js/{module}');"
        f" return ({script})(m, arg); }}",
        arg,
    )


def test_hit_test_prefers_the_smallest_outline_and_forgives_near_misses(
    page: Any, live_server: Any
) -> None:
    """Nested outlines: the inner one wins inside it; a near miss counts only within tolerance."""
    objects = [
        {"id": "big", "outline": SQUARE},
        {"id": "small", "outline": INNER},
        {"id": "far", "outline": FAR},
    ]
    script = """(m, objects) => [
        m.hitTest(objects, 50, 50), m.hitTest(objects, 10, 10), m.hitTest(objects, 150, 10),
        m.hitTest(objects, 195, 10, 6), m.hitTest(objects, 195, 10, 4), m.hitTest([], 1, 1, 9),
    ]"""
    assert run_module(page, live_server, "geometry.js", script, objects) == [
        "small", "big", None, "far", None, None,
    ]


def test_client_coordinates_map_to_image_pixels(page: Any, live_server: Any) -> None:
    """A click on a scaled (and cropped) image maps back to the image's own pixels."""
    script = """(m) => {
        const rect = {left: 110, top: 20, width: 320, height: 240};
        return [
            m.clientToImage(110 + 160, 20 + 120, rect, {x: 0, y: 0, width: 640, height: 480}),
            m.clientToImage(110 + 160, 20 + 120, rect, {x: 100, y: 50, width: 160, height: 120}),
        ];
    }"""
    assert run_module(page, live_server, "geometry.js", script, None) == [[320, 240], [180, 110]]


def test_view_box_frames_the_objects_at_the_image_aspect(page: Any, live_server: Any) -> None:
    """Small blocks in the middle are framed with a margin, at 4:3, inside the image; objects
    spread over the image (or none at all) leave the whole image in view."""
    script = """(m) => [
        m.viewBox([{id: "a", outline: [[300, 200], [340, 200], [340, 230], [300, 230]]},
                   {id: "b", outline: [[400, 210], [420, 210], [420, 240], [400, 240]]}], 640, 480),
        m.viewBox([{id: "a", outline: [[0, 0], [10, 0], [10, 10]]},
                   {id: "b", outline: [[600, 400], [630, 400], [630, 470]]}], 640, 480),
        m.viewBox([], 640, 480),
        m.viewBox([{id: "a", outline: [[2, 2], [12, 2], [12, 12], [2, 12]]}], 640, 480),
    ]"""
    framed, spread, empty, corner = run_module(page, live_server, "geometry.js", script, None)
    # bounding box 300..420 x 200..240, margin max(32, 0.35 * 120) = 42 -> 204 wide, 153 high
    assert framed["width"] == pytest.approx(204) and framed["height"] == pytest.approx(153)
    assert framed["x"] == pytest.approx(360 - 102) and framed["y"] == pytest.approx(220 - 76.5)
    assert spread == empty == {"x": 0, "y": 0, "width": 640, "height": 480}
    assert (corner["x"], corner["y"]) == (0, 0), "a view near the corner stays inside the image"


def test_cross_validation_table_has_the_paper_layout(page: Any, live_server: Any) -> None:
    """22 environments, 5 categories, the average: three column groups of ten rows, as Table I."""
    envs = [f"e{c}_{i}" for c in range(1, 6) for i in range(1, 6 if c < 5 else 3)]
    rows = [{"split": "environment", "held_out": e, "t_lklh": 0.9, "kl": 0.1} for e in envs]
    rows += [{"split": "category", "held_out": str(c), "t_lklh": 0.8, "kl": 0.2} for c in "12345"]
    rows.append({"split": "average", "held_out": "average", "t_lklh": 0.863, "kl": 0.22})
    script = """(m, rows) =>
        m.cvColumns(m.normaliseCv(rows)).map((column) => column.map((r) => r && r.name))"""
    columns = run_module(page, live_server, "cvtable.js", script, rows)
    assert columns == [
        envs[:10],
        envs[10:20],
        ["e5_1", "e5_2", None, "γ1", "γ2", "γ3", "γ4", "γ5", None, "average"],
    ]


def test_retries_transient_failures_but_not_client_errors(page: Any, live_server: Any) -> None:
    """503 and 429 are retried with the same body; a 422 is not, and its detail is kept."""
    answers = {
        "flaky": [(503, {"detail": "busy"}), (429, {"detail": "slow down"}), (200, {"ok": 1})],
        "invalid": [(422, {"detail": "outcome is wrong"}), (200, {"ok": 1})],
    }
    bodies: dict[str, list[str | None]] = {"flaky": [], "invalid": []}

    def answer(route: Any) -> None:
        name = route.request.url.rsplit("/", 1)[-1]
        bodies[name].append(route.request.post_data)
        status, body = answers[name][len(bodies[name]) - 1]
        route.fulfill(status=status, json=body)

    page.route("**/api/test/*", answer)
    script = """async (m) => {
        const options = {method: "POST", json: {client_id: "same"}};
        const timing = {delays: [10, 10, 10]};
        const ok = await m.requestWithRetry("/api/test/flaky", options, timing);
        let refused = null;
        try { await m.requestWithRetry("/api/test/invalid", options, timing); }
        catch (error) { refused = [error.constructor.name, error.status, error.detail]; }
        return [ok.status, ok.body, refused];
    }"""
    result = run_module(page, live_server, "api.js", script, None)
    assert result == [200, {"ok": 1}, ["ApiError", 422, "outcome is wrong"]]
    assert bodies["flaky"] == ['{"client_id":"same"}'] * 3
    assert len(bodies["invalid"]) == 1


def test_el_inserts_strings_as_text(page: Any, live_server: Any) -> None:
    """Markup in a string passed to el() stays text: no element is created from it."""
    script = """(m, text) => {
        const node = m.el("p", {class: "x"}, text, " and ", m.el("b", {}, "bold"));
        return [node.textContent, node.querySelectorAll("img").length, node.children.length];
    }"""
    text = "<img src=x onerror=alert(1)>"
    assert run_module(page, live_server, "dom.js", script, text) == [f"{text} and bold", 0, 1]


RELATIONS = ["next_to", "left_of", "on"]


def test_words_build_one_relation_with_the_landmark_after_it(page: Any, live_server: Any) -> None:
    """words.js: a click adds to the part being built (the landmark once a relation is chosen)
    or takes the word out of it; one relation; at most 4 lexicon words; relations read as words."""
    script = """(m, rel) => {
        const click = (words, word) => m.clickWord(words, word, rel, 4);
        let w = ["red"];
        w = click(w, "next_to").words;
        const second = click(w, "left_of");
        w = click(w, "red").words;                  // red again: the landmark's word
        const pressed = [m.isPressed(w, "red", rel), m.isPressed(w, "next_to", rel)];
        const built = w.join(" ");
        const again = click(w, "red").words.join(" "); // out of the landmark, not the referent
        const full = click(["a", "b", "next_to", "c", "d"], "e");
        return {
            refusedSecond: [second.words.join(" "), second.refused],
            built, pressed, again,
            full: [full.words.length, full.refused],
            noRelation: m.removeAt(["red", "next_to", "blue", "red"], 1, rel).join(" "),
            parts: m.partsOf(["on", "green"], rel),
            step: [m.nextStep(["red", "in_front_of"], [...rel, "in_front_of"]), m.nextStep(w, rel)],
            read: [m.readable("red in_front_of  blue"), m.readable("green left"),
                   m.wordLabel("on")],
        };
    }"""
    result = run_module(page, live_server, "words.js", script, RELATIONS)
    assert result["refusedSecond"][0] == "red next_to"
    assert "One relation per description" in result["refusedSecond"][1]
    assert "“next to”" in result["refusedSecond"][1]
    assert result["built"] == "red next_to red"
    assert result["pressed"] == [True, True]
    assert result["again"] == "red next_to"
    assert result["full"][0] == 5 and "At most 4 words" in result["full"][1]
    assert result["noRelation"] == "red blue", "a removed relation's landmark joins the referent"
    assert result["parts"] == {"referent": [], "relation": "on", "landmark": ["green"]}
    hint = "Now click words for the other block, the one yours is in front of."
    assert result["step"] == [hint, ""]
    assert result["read"] == ["red in front of blue", "green left", "on"]
