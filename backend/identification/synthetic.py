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


# ----------------------------------------------------------------------------- relations

#: The relation words of the bundled lexicon.
RELATIONS = ("next_to", "left_of", "right_of", "behind", "in_front_of", "on")


def stack_objects(rng: np.random.Generator, env: Environment, n_stacks: int) -> Environment:
    """``env`` with ``n_stacks`` objects moved onto others, as a camera from the front sees a
    stack: centred over the support, the bottom edge in the upper part of its top face."""
    n = env.n_objects
    if n < 2 or n_stacks < 1:
        return env
    features = env.features.copy()
    col = {c: i for i, c in enumerate(env.feature_names)}
    order = rng.permutation(n)
    for k in range(min(n_stacks, n // 2)):
        top, support = order[2 * k], order[2 * k + 1]
        x_s, y_s, h_s = (features[support, col[c]] for c in ("x", "y", "height"))
        h_t = features[top, col["height"]]
        features[top, col["x"]] = x_s + rng.normal(0.0, 0.004)
        features[top, col["y"]] = y_s - 0.2 * h_s - h_t / 2
    return Environment(env.name, env.object_ids, features, env.feature_names, env.category)


def relation_meaning(env: Environment, relation: str) -> np.ndarray:
    """M[o, l]: how well "o <relation> l" fits according to the simulated annotators."""
    x, y = env.column("x"), env.column("y")
    w, h = env.column("width"), env.column("height")
    dx, dy = x[:, None] - x[None, :], y[:, None] - y[None, :]
    d = np.hypot(dx, dy)
    n = env.n_objects
    closeness = -2.0 * d / max(float(d.sum() / max(n * (n - 1), 1)), 1e-6)
    if relation == "next_to":
        return 2.0 * closeness
    if relation in ("left_of", "right_of", "behind", "in_front_of"):
        offset = {"left_of": -dx, "right_of": dx, "behind": -dy, "in_front_of": dy}[relation]
        return 3.0 * np.tanh(offset / 0.04) + closeness
    if relation == "on":
        left = np.maximum((x - w / 2)[:, None], (x - w / 2)[None, :])
        right = np.minimum((x + w / 2)[:, None], (x + w / 2)[None, :])
        overlap = np.clip(right - left, 0.0, None) / w[:, None]
        gap = np.abs((y + h / 2)[:, None] - y[None, :]) / h[None, :]
        return 4.0 * overlap - 4.0 * gap
    raise ValueError(f"unknown relation {relation!r}; known: {', '.join(RELATIONS)}")


def relational_utility(
    env: Environment, referent: Sequence[str], relation: str, landmark: Sequence[str]
) -> np.ndarray:
    """The simulated annotators' utility of each object for ``referent relation landmark``:
    referent meaning + log sum_{l != o} P(l | landmark) exp(M[o, l]) (a person weighs the
    likely landmarks), P(l | landmark) the softmax of the landmark symbols' meaning."""
    lm = np.sum([symbol_meaning(env, s) for s in landmark], axis=0)
    p = np.exp(lm - lm.max())
    p /= p.sum()
    m = relation_meaning(env, relation)
    weights = np.broadcast_to(p, m.shape).copy()
    np.fill_diagonal(weights, 0.0)
    with np.errstate(divide="ignore"):
        mix = np.log(np.maximum((weights * np.exp(m - m.max())).sum(axis=1), 1e-300)) + m.max()
    ref = np.sum([symbol_meaning(env, s) for s in referent], axis=0) if referent else 0.0
    return ref + mix


def relational_selections(
    rng: np.random.Generator,
    env: Environment,
    description: tuple[Sequence[str], str, Sequence[str]],
    n_annotators: int,
    noise: float = 0.5,
    margin: float = 0.4,
) -> list[tuple[str, ...]]:
    """Each simulated annotator's selection for a (referent, relation, landmark) description."""
    utility = relational_utility(env, *description)
    noisy = utility[None, :] + noise * rng.gumbel(size=(n_annotators, env.n_objects))
    chosen = noisy >= noisy.max(axis=1, keepdims=True) - margin
    ids = np.asarray(env.object_ids, dtype=object)
    return [tuple(ids[row]) for row in chosen]


def random_relational_description(
    rng: np.random.Generator,
    env: Environment,
    relations: Sequence[str] = RELATIONS,
    suits: np.ndarray | None = None,
) -> tuple[tuple[str, ...], str, tuple[str, ...]]:
    """A random target's description through the landmark that fits a random relation best:
    zero or one referent symbol, the relation, and one or two symbols that suit the landmark."""
    suits = suits if suits is not None else suiting_symbols(symbol_meanings(env))
    relation = str(rng.choice(list(relations)))
    target = int(rng.integers(env.n_objects))
    m = relation_meaning(env, relation)[target].copy()
    m[target] = -np.inf
    landmark_object = int(np.argmax(m))

    def fitting(obj: int, k: int) -> tuple[str, ...]:
        words = [s for s, ok in zip(PAPER_SYMBOLS, suits[:, obj], strict=True) if ok]
        colour = [s for s in words if _GROUP_OF[s] == "color"]
        pool = colour + [s for s in words if s not in colour]
        return tuple(pool[:k])

    landmark = fitting(landmark_object, int(rng.integers(1, 3))) or ("left",)
    referent = fitting(target, int(rng.integers(0, 2)))
    return referent, relation, landmark


def random_relational_dataset(
    rng: np.random.Generator,
    n_environments: int,
    relational_per_environment: int = 12,
    plain_per_environment: int = 12,
    annotators: int = 10,
    n_objects: tuple[int, int] = (4, 10),
    relations: Sequence[str] = RELATIONS,
) -> Dataset:
    """Synthetic environments ``rel_<i>`` (one or two stacks each) with plain and relational
    descriptions answered by simulated annotators (all marked synthetic)."""
    envs: dict[str, Environment] = {}
    idents: list[Identification] = []
    names = [f"sim{a}" for a in range(annotators)]
    for i in range(n_environments):
        n = int(rng.integers(n_objects[0], n_objects[1] + 1))
        env = stack_objects(rng, random_environment(rng, n, f"rel_{i}", i % 5 + 1), 1 + i % 2)
        envs[env.name] = env
        meanings = symbol_meanings(env)
        suits = suiting_symbols(meanings)
        for _ in range(plain_per_environment):
            description = random_description(rng, env, meanings=meanings, suits=suits)
            for a, sel in enumerate(simulated_selections(rng, env, description, annotators)):
                idents.append(Identification(env.name, description, sel, names[a], True))
        for _ in range(relational_per_environment):
            parts = random_relational_description(rng, env, relations, suits)
            words = (*parts[0], parts[1], *parts[2])
            for a, sel in enumerate(relational_selections(rng, env, parts, annotators)):
                idents.append(Identification(env.name, words, sel, names[a], True))
    return Dataset(envs, idents)
