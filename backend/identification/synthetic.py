"""SYNTHETIC TEST DATA: generated environments and simulated annotators for tests and benchmarks.

Nothing here is human data. Environments have plausible raw 2D features of painted blocks seen
by a camera (see :data:`backend.identification.environment.RAW_2D_FEATURES`); a simulated
annotator scores every object by a hand-written meaning of each paper symbol (e.g. ``left`` is
"smallest x relative to the other objects"), adds Gumbel noise and selects the best object plus
any other within a small margin. Every identification is marked ``synthetic=True``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from backend.identification.dataset import Dataset, Identification
from backend.identification.environment import RAW_2D_FEATURES, Environment

#: Nominal hue (degrees, OpenCV's hue circle), hue strength and lightness of the block colours.
COLOR_APPEARANCE: dict[str, tuple[float, float, float]] = {
    "red": (2.0, 0.75, 0.45),
    "yellow": (52.0, 0.75, 0.55),
    "green": (125.0, 0.6, 0.38),
    "blue": (225.0, 0.65, 0.42),
    "white": (40.0, 0.04, 0.91),
}
CHROMATIC = ("red", "yellow", "green", "blue")
PAPER_SYMBOLS = (
    "left",
    "right",
    "top",
    "bottom",
    "thin",
    "wide",
    "short",
    "tall",
    "small",
    "big",
    "red",
    "green",
    "blue",
    "yellow",
    "white",
)
_GROUP_OF = {
    "left": "x",
    "right": "x",
    "top": "y",
    "bottom": "y",
    "thin": "shape",
    "wide": "shape",
    "short": "shape",
    "tall": "shape",
    "small": "size",
    "big": "size",
    "red": "color",
    "green": "color",
    "blue": "color",
    "yellow": "color",
    "white": "color",
}


def random_environment(
    rng: np.random.Generator,
    n_objects: int,
    name: str,
    category: int | None = None,
    colors: Sequence[str] | None = None,
) -> Environment:
    """A synthetic environment of ``n_objects`` blocks with plausible raw 2D features."""
    colors = list(colors) if colors is not None else list(COLOR_APPEARANCE)
    chosen = rng.choice(colors, size=n_objects)
    hue_deg = np.array([COLOR_APPEARANCE[c][0] for c in chosen]) + rng.normal(0, 4, n_objects)
    strength = np.array([COLOR_APPEARANCE[c][1] for c in chosen]) * rng.uniform(
        0.85, 1.1, n_objects
    )
    light = np.array([COLOR_APPEARANCE[c][2] for c in chosen]) + rng.normal(0, 0.02, n_objects)
    width = rng.uniform(0.03, 0.15, n_objects)
    height = rng.uniform(0.03, 0.2, n_objects)
    spread = rng.uniform(0.15, 0.4)  # how far the scene extends around the image centre
    centre = rng.uniform(0.4, 0.6, 2)
    x = np.clip(centre[0] + rng.uniform(-spread, spread, n_objects), 0.03, 0.97)
    y = np.clip(centre[1] + rng.uniform(-spread, spread, n_objects) * 0.7, 0.05, 0.95)
    columns = {
        "x": x,
        "y": y,
        "width": width,
        "height": height,
        "area": width * height * rng.uniform(0.7, 0.95, n_objects),
        "hue": np.radians(hue_deg) % (2 * math.pi),
        "hue_strength": np.clip(strength, 0.0, 1.0),
        "lightness": np.clip(light, 0.0, 1.0),
    }
    features = np.column_stack([columns[n] for n in RAW_2D_FEATURES])
    object_ids = tuple(f"o{j}" for j in range(n_objects))
    return Environment(name=name, object_ids=object_ids, features=features, category=category)


def _z(values: np.ndarray) -> np.ndarray:
    return (values - values.mean()) / max(float(values.std()), 1e-6)


def _color_of(env: Environment) -> np.ndarray:
    """The colour name an annotator sees for each object."""
    hue_deg = np.degrees(env.column("hue"))
    names = np.array(CHROMATIC)
    nominal = np.array([COLOR_APPEARANCE[c][0] for c in CHROMATIC])
    gap = np.abs((hue_deg[:, None] - nominal[None, :] + 180.0) % 360.0 - 180.0)
    out = names[np.argmin(gap, axis=1)].astype(object)
    out[(env.column("hue_strength") < 0.2) & (env.column("lightness") > 0.75)] = "white"
    return out


def symbol_meaning(env: Environment, symbol: str) -> np.ndarray:
    """How well each object fits ``symbol`` according to the simulated annotators (higher fits)."""
    x, y = env.column("x"), env.column("y")
    w, h = env.column("width"), env.column("height")
    meanings = {
        "left": lambda: -_z(x),
        "right": lambda: _z(x),
        "top": lambda: -_z(y),
        "bottom": lambda: _z(y),
        "thin": lambda: -_z(np.log(w / h)),
        "wide": lambda: _z(np.log(w / h)),
        "short": lambda: -_z(h),
        "tall": lambda: _z(h),
        "small": lambda: -_z(np.log(env.column("area"))),
        "big": lambda: _z(np.log(env.column("area"))),
    }
    if symbol in meanings:
        return 1.5 * meanings[symbol]()
    if symbol in COLOR_APPEARANCE:
        return np.where(_color_of(env) == symbol, 3.0, -3.0)
    return np.zeros(env.n_objects)


def symbol_meanings(env: Environment) -> dict[str, np.ndarray]:
    """:func:`symbol_meaning` of every paper symbol in ``env``."""
    return {s: symbol_meaning(env, s) for s in PAPER_SYMBOLS}


def suiting_symbols(meanings: dict[str, np.ndarray]) -> np.ndarray:
    """(n_symbols, n_objects) mask: the object is among the two that best fit the paper symbol."""
    table = np.vstack([meanings[s] for s in PAPER_SYMBOLS])
    second = np.sort(table, axis=1)[:, -min(2, table.shape[1])]
    return (table >= second[:, None]) & (table > 0)


def simulated_selections(
    rng: np.random.Generator,
    env: Environment,
    description: Sequence[str],
    n_annotators: int,
    noise: float = 0.5,
    margin: float = 0.4,
    meanings: dict[str, np.ndarray] | None = None,
) -> list[tuple[str, ...]]:
    """Each simulated annotator's selection (object ids) for ``description`` in ``env``."""
    meanings = meanings if meanings is not None else {}
    utility = np.sum(
        [meanings[s] if s in meanings else symbol_meaning(env, s) for s in description], axis=0
    )
    noisy = utility[None, :] + noise * rng.gumbel(size=(n_annotators, env.n_objects))
    chosen = noisy >= noisy.max(axis=1, keepdims=True) - margin
    ids = np.asarray(env.object_ids, dtype=object)
    return [tuple(ids[row]) for row in chosen]


def random_description(
    rng: np.random.Generator,
    env: Environment,
    target: int | None = None,
    meanings: dict[str, np.ndarray] | None = None,
    suits: np.ndarray | None = None,
) -> tuple[str, ...]:
    """One to three paper symbols, from different groups, that suit object ``target`` (random if
    None): symbols for which it is among the two best-fitting objects of ``env``."""
    target = int(rng.integers(env.n_objects)) if target is None else target
    if suits is None:
        suits = suiting_symbols(meanings if meanings is not None else symbol_meanings(env))
    fitting = [s for s, ok in zip(PAPER_SYMBOLS, suits[:, target], strict=True) if ok]
    if not fitting:
        fitting = list(PAPER_SYMBOLS[:4])
    n_symbols = int(rng.choice([1, 2, 3], p=[0.4, 0.4, 0.2]))
    symbols: list[str] = []
    for i in rng.permutation(len(fitting)):
        s = fitting[i]
        if all(_GROUP_OF[t] != _GROUP_OF[s] for t in symbols):
            symbols.append(s)
        if len(symbols) == n_symbols:
            break
    return tuple(symbols)


def random_dataset(
    rng: np.random.Generator,
    n_environments: int,
    descriptions_per_environment: int = 30,
    annotators: int = 10,
    n_objects: tuple[int, int] = (3, 20),
    n_categories: int = 5,
    symbols: Sequence[str] | None = None,
) -> Dataset:
    """A synthetic dataset: environments ``syn_<i>`` of n_objects[0]..n_objects[1] blocks, random
    descriptions (or only the given ``symbols``, one per description) and simulated annotators."""
    envs: dict[str, Environment] = {}
    idents: list[Identification] = []
    names = [f"sim{a}" for a in range(annotators)]
    for i in range(n_environments):
        category = i * n_categories // n_environments + 1
        env = random_environment(
            rng, int(rng.integers(n_objects[0], n_objects[1] + 1)), f"syn_{i}", category
        )
        envs[env.name] = env
        meanings = symbol_meanings(env)
        suits = suiting_symbols(meanings)
        used: set[frozenset[str]] = set()
        for _ in range(descriptions_per_environment):
            for _attempt in range(20):  # prefer descriptions not yet used here, as in the paper
                description = (
                    (str(rng.choice(list(symbols))),)
                    if symbols
                    else random_description(rng, env, meanings=meanings, suits=suits)
                )
                if frozenset(description) not in used:
                    break
            used.add(frozenset(description))
            selections = simulated_selections(rng, env, description, annotators, meanings=meanings)
            idents.extend(
                Identification(env.name, description, selected, names[a], True)
                for a, selected in enumerate(selections)
            )
    return Dataset(envs, idents)
