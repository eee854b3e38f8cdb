"""Take docs/img/describe.png: the describe round with relation chips (not a test; pytest does
not collect it).

    .venv/bin/python tests/browser/describe_screenshot.py [--out docs/img/describe.png]

It starts its own server (the app under uvicorn in a thread, as the browser tests do) on a
temporary data directory seeded from the ``sim`` source (the paper and relational environments;
the first start renders them, about half a minute), with every round a describe round. If the
seed's model has no relations, a relational one is fitted and served
(``tests/browser/served_models.py``). It finds a player whose describe target is in a relational
scene (``r1`` if it can), builds a ``colour relation colour`` description of the target by
clicking the chips (the one the model reads as the target best, with a referent colour that
fits it and a landmark colour that singles out another block), and takes the picture.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from playwright.sync_api import sync_playwright

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.browser.conftest import CHROMIUM, CHROMIUM_ARGS, serve_in_thread
from tests.browser.served_models import fit_model, serve

OUT = Path(__file__).resolve().parents[2] / "docs" / "img" / "describe.png"
COLOURS = ("red", "green", "blue", "yellow", "white")


def relational_model(server: Any) -> Any:
    """The serving model, made relational if the seed's is not."""
    services = server.app.state.services
    if not services.registry.current.model.lexicon_.relations:
        serve(services.factory, fit_model(services.factory, relational=True), "screenshot")
        services.registry.load_active(services.factory)
        print("the seed's model has no relations: serving a fitted relational one")
    return services.registry.current.model


def new_player(server: Any, n: int) -> dict[str, str]:
    """A player stored straight in the store (the API creates at most 30 a minute per client)."""
    from annotation_db.queries import create_player
    from annotation_db.session import transaction

    player = {"player_id": f"screenshot-{n:03d}", "token": f"screenshot-token-{n:03d}-{'x' * 20}",
              "display_name": "Ada"}
    with transaction(server.app.state.services.factory) as session:
        create_player(session, player["player_id"], "Ada", player["token"])
    return player


def player_in_a_relational_scene(page: Any, server: Any, tries: int = 200) -> dict[str, str]:
    """A new player whose describe target is in r1 (else another relational scene, else the
    last one tried)."""
    fallback = None
    for n in range(tries):
        player = new_player(server, n)
        headers = {"X-Player-Token": player["token"]}
        task = page.request.get(server.url + "/api/describe-tasks/next", headers=headers).json()
        if task["environment_id"] == "r1":
            return player
        if fallback is None and task["environment_id"].startswith("r"):
            fallback = player
    return fallback or player


def best_relational_words(model: Any, server: Any, task: dict[str, Any]) -> list[str]:
    """The ``colour relation colour`` description a person would give: the model reads the
    target in it, the referent colour fits the target and the landmark colour singles out
    another block (the product of the three)."""
    env = server.app.state.services.catalog.environments[task["environment_id"]].environment
    target = env.object_ids.index(task["target"]["id"])
    colours = [c for c in COLOURS if c in model.lexicon_.symbols]
    alone = {c: model.predict_proba(env, (c,)) for c in colours}
    fits = {c: float(p[target] / p.max()) for c, p in alone.items()}
    singles = {c: float(np.delete(p, target).max()) for c, p in alone.items()}
    candidates = [
        [a, r, b] for a in colours for r in model.lexicon_.relations for b in colours
    ]
    scores = [
        float(model.predict_proba(env, tuple(words))[target]) * fits[words[0]] * singles[words[2]]
        for words in candidates
    ]
    return candidates[int(np.argmax(scores))]


def main(argv: list[str] | None = None) -> int:
    """Start the server, play into a describe round, build the description, take the picture."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as data:
        for server in serve_in_thread(Path(data), "screenshot", seed_source="sim",
                                      describe_every=1):
            model = relational_model(server)
            with sync_playwright() as playwright:
                browser = playwright.chromium.launch(executable_path=str(CHROMIUM),
                                                     args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 1280, "height": 1000})
                page.goto(server.url + "/")
                player = player_in_a_relational_scene(page, server)
                page.evaluate("p => localStorage.setItem('deixis.player', JSON.stringify(p))",
                              player)
                page.reload()
                page.wait_for_load_state("networkidle")  # the describe_every setting has come
                with page.expect_response(lambda r: "/api/describe-tasks/next" in r.url) as got:
                    page.click("#continue")
                task = got.value.json()
                page.wait_for_selector('#describe-stage[data-ready="true"]')
                words = best_relational_words(model, server, task)
                for word in words:
                    page.click(f'#describe-area .chip[data-word="{word}"]')
                page.mouse.move(0, 0)
                page.screenshot(path=str(args.out), full_page=True)
                print(f"{args.out}: {task['environment_id']}, target {task['target']['id']}, "
                      f"{' '.join(words)}")
                browser.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
