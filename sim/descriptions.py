"""What the lexicon's words mean in a scene, and the seeded procedure that writes its descriptions.

**Ground-truth semantics.** :func:`symbol_degrees` gives, for one scene read by one person (an
:class:`Interpretation`), a degree in (0, 1] to which each symbol applies to each block. Words are
contextual, as people use them (paper section IV-A): a block's position, height, slenderness and
size are first ranked within the scene on a 0..1 scale (0 = the leftmost / lowest / thinnest /
smallest block, 1 = the other extreme; all 0.5 when the scene shows no real difference), then a
soft threshold says how far from the extreme a block still counts: ``left`` is
``sigmoid((threshold - u_x) / softness)``. Positions are as seen from the head camera, with
perspective: ``left`` is to the left in its view, ``top`` higher in it (far from the robot).
``tall``/``short`` read the block's height, ``thin``/``wide`` its slenderness (width across the
view against height), ``small``/``big`` its size (volume, and a long block looks bigger); a
reading mixes the real ones with how they look in the view, where a bar pointing away looks tall
and thin and a near block big (``image_reliance``). Colour words read the
block's paint, with a tolerance for near colours (is wood ``yellow``?).

**Descriptions (paper section IV-B-1).** :func:`generate_descriptions` enumerates every set of up
to four non-contradictory symbols and keeps, for each block, the sets a person could use for it:
every word applies to the block, or singles it out among the blocks that the other words leave,
the block among them (``red right`` for the rightmost red block even if it stands in the
middle). Each kept set is
*minimal* (identifies the block and no smaller subset does), *over-specific* (identifies it, but a
subset already would) or *ambiguous* (fits other blocks about as well). Each environment gets
:data:`DESCRIPTIONS_PER_ENVIRONMENT` descriptions (29; 40 for the two large category-5
environments; 660 in all), all different, spread evenly over its blocks (a block with fewer
usable sets than its share hands the rest to the block with the most left), each drawn with a
seeded generator from the three kinds (45 % minimal, 25 % over-specific, 30 % ambiguous),
shorter sets more likely.

The committed data, ``sim/data/descriptions.json``, is exactly :func:`generate_all` (a test checks
it); regenerate it with ``python -m sim.descriptions``.
"""

from __future__ import annotations

import itertools
import json
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from backend.identification.lexicon import load_lexicon
from sim.scene import COLORS, Block, Scene, load_scene, paper_scene_paths

DESCRIPTIONS_PATH = Path(__file__).with_name("data") / "descriptions.json"
DESCRIPTION_SEED = 2016
DESCRIPTIONS_PER_ENVIRONMENT = 29
LARGE_ENVIRONMENT_DESCRIPTIONS = 40  # category 5: two environments with many more objects
MAX_SYMBOLS = 4

#: The symbols this module gives a meaning to, in lexicon order.
POSITION_SYMBOLS = ("left", "right", "top", "bottom")
GEOMETRY_SYMBOLS = ("thin", "wide", "short", "tall", "small", "big")
COLOUR_SYMBOLS = ("red", "green", "blue", "yellow", "white")
SYMBOLS = POSITION_SYMBOLS + GEOMETRY_SYMBOLS + COLOUR_SYMBOLS
OPPOSITES = (("left", "right"), ("top", "bottom"), ("thin", "wide"), ("short", "tall"),
             ("small", "big"))

#: How much a block of the second colour looks like the first word at full colour tolerance;
#: an interpretation scales these by its ``colour_tolerance``.
COLOUR_CONFUSION: dict[tuple[str, str], float] = {
    ("yellow", "wood"): 0.75,
    ("white", "wood"): 0.25,
    ("red", "wood"): 0.10,
    ("white", "yellow"): 0.15,
    ("yellow", "white"): 0.12,
    ("green", "yellow"): 0.06,
    ("yellow", "green"): 0.05,
    ("green", "blue"): 0.05,
    ("blue", "green"): 0.05,
}
MIN_DEGREE = 1e-3
POSITION_MIN_RANGE = 0.04  # metres: closer than this, nobody is "more left" than anyone
GEOMETRY_MIN_RANGE = float(np.log(1.25))  # a 25 % difference is the least people call "bigger"
#: Slenderness (log width - half log height) must differ by this for "thin"/"wide": cubes of
#: 4 to 6 cm differ by 0.2 and are all just cubes; a standing bar and a cube differ by 0.66.
SHAPE_MIN_RANGE = 0.35
#: Where people look from: the robot's head camera (eye, target; table frame, metres). Fixed here
#: so that the committed descriptions do not change when the simulated camera is tuned.
VIEWPOINT = ((0.0, -0.62, 0.72), (0.0, 0.0, 0.0))

KIND_SHARES = {"minimal": 0.45, "over-specific": 0.25, "ambiguous": 0.30}
#: Relative preference for a description's number of symbols, per kind.
LENGTH_WEIGHTS = {
    "minimal": {1: 1.0, 2: 0.8, 3: 0.3, 4: 0.1},
    "over-specific": {1: 0.0, 2: 1.0, 3: 0.8, 4: 0.4},
    "ambiguous": {1: 1.0, 2: 0.7, 3: 0.3, 4: 0.1},
}
#: A block fits "about as well" as the best one if its score is at least this share of the best.
PLAUSIBLE_RATIO = 0.5


@dataclass(frozen=True)
class Interpretation:
    """How one person reads the lexicon: thresholds, tolerances and strictness."""

    position_threshold: float = 0.3  # share of the scene's spread that still counts as "left"
    geometry_threshold: float = 0.3  # the same for tall/short, thin/wide, small/big
    softness: float = 0.08  # width of the soft threshold (on the 0..1 rank scale)
    geometry_strictness: float = 1.0  # exponent on geometry degrees (> 1: stricter)
    colour_tolerance: float = 0.2  # 0: colours must match exactly; 1: near colours count a lot
    image_reliance: float = 0.25  # 0: real height and size; 1: as they look in the view


DESCRIBER = Interpretation()


@dataclass(frozen=True)
class Description:
    """One description of an environment: its symbols and the block its writer meant."""

    id: str
    environment: str
    symbols: tuple[str, ...]
    intended: str

    @property
    def text(self) -> str:
        """The symbols separated by spaces."""
        return " ".join(self.symbols)

    def to_dict(self) -> dict[str, Any]:
        """The JSON record (without the environment, which keys the list)."""
        return {"id": self.id, "description": list(self.symbols), "intended": self.intended}


# ----------------------------------------------------------------------------- semantics


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def _rank_scale(values: np.ndarray, min_range: float,
                context: np.ndarray | None = None) -> np.ndarray:
    """Values mapped to 0..1 between the extremes of the context blocks (default: all), clipped;
    0.5 everywhere if the context's values hardly differ."""
    among = values if context is None or not context.any() else values[context]
    lo, hi = float(among.min()), float(among.max())
    if hi - lo < min_range:
        return np.full(values.shape, 0.5)
    return np.clip((values - lo) / (hi - lo), 0.0, 1.0)


def block_colour_name(block: Block) -> str:
    """The block's named colour (an ``rgb`` block gets the nearest named colour)."""
    if block.color is not None:
        return block.color
    rgb = np.asarray(block.nominal_rgb)
    names = list(COLORS)
    return names[int(np.argmin([np.sum((rgb - np.asarray(COLORS[n])) ** 2) for n in names]))]


def _view_frame() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Eye, forward, right and up axes of :data:`VIEWPOINT`, and its distance to the target."""
    eye, target = (np.asarray(v, dtype=np.float64) for v in VIEWPOINT)
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    return eye, forward, right, np.cross(right, forward), float(np.linalg.norm(target - eye))


def _project(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 3) as seen from :data:`VIEWPOINT`: across (to the right) and up (towards the
    image top), in metres at the target's distance, with perspective."""
    eye, forward, right, up, distance = _view_frame()
    rel = points - eye
    scale = distance / (rel @ forward)
    return (rel @ right) * scale, (rel @ up) * scale


def _corners(block: Block, base: float = 0.0) -> np.ndarray:
    """The block's eight corners, shape (8, 3) (``base``: height of its bottom face)."""
    footprint = block.footprint()
    return np.vstack(
        [np.column_stack([footprint, np.full(4, z)]) for z in (base, base + block.size[2])]
    )


def scene_measures(scene: Scene) -> dict[str, np.ndarray]:
    """Each block's ground-truth measures, one array per measure: where its centre appears from
    the head camera (x, y); its real height, size and slenderness (log width across the view -
    half log height) and the same as they look in the view (``seen``; logs)."""
    base = [scene.base_height(b.id) for b in scene.blocks]  # 0 unless stacked
    centres = np.array(
        [[*b.position, z + b.size[2] / 2] for b, z in zip(scene.blocks, base, strict=True)]
    )
    x, y = _project(centres)
    corners = np.stack([_corners(b, z) for b, z in zip(scene.blocks, base, strict=True)])
    across, up = _project(corners)  # (n_blocks, 8)
    seen_width, seen_height = np.ptp(across, axis=1), np.ptp(up, axis=1)
    sides = np.array([b.size for b in scene.blocks])
    across_x = np.stack([b.footprint()[:, 0] for b in scene.blocks])  # width across the view
    return {
        "x": x,
        "y": y,
        "log_height": np.log(sides[:, 2]),
        "log_seen_height": np.log(seen_height),
        "slenderness": np.log(np.ptp(across_x, axis=1)) - 0.5 * np.log(sides[:, 2]),
        "seen_slenderness": np.log(seen_width) - 0.5 * np.log(seen_height),
        "log_size": np.log(sides.prod(axis=1)) + 0.5 * np.log(sides.max(axis=1)),
        "log_seen_size": np.log(seen_width * seen_height),
    }


#: Rank name -> (measure, least difference that counts).
RANKS: dict[str, tuple[str, float]] = {
    "u_x": ("x", POSITION_MIN_RANGE),
    "u_y": ("y", POSITION_MIN_RANGE),
    "u_height": ("log_height", GEOMETRY_MIN_RANGE),
    "u_width": ("slenderness", SHAPE_MIN_RANGE),
    "u_size": ("log_size", GEOMETRY_MIN_RANGE),
}


def ranks_from_measures(measures: dict[str, np.ndarray], context: np.ndarray | None = None,
                        image_reliance: float = 0.0) -> dict[str, np.ndarray]:
    """The measures ranked on 0..1 among the ``context`` blocks (a boolean mask; default all).

    ``image_reliance`` in 0..1 says how much height, size and slenderness are judged by how the
    block looks in the view (a bar pointing away looks tall and thin, a near block looks big)
    rather than by the real block.
    """
    w = image_reliance
    judged = dict(measures)
    judged["log_height"] = (1 - w) * measures["log_height"] + w * measures["log_seen_height"]
    judged["log_size"] = (1 - w) * measures["log_size"] + w * measures["log_seen_size"]
    judged["slenderness"] = (1 - w) * measures["slenderness"] + w * measures["seen_slenderness"]
    return {r: _rank_scale(judged[m], least, context) for r, (m, least) in RANKS.items()}


def scene_ranks(scene: Scene, image_reliance: float = 0.0) -> dict[str, np.ndarray]:
    """The measures ranked within the scene on 0..1: u_x, u_y, u_height, u_width, u_size."""
    return ranks_from_measures(scene_measures(scene), image_reliance=image_reliance)


def colour_degrees(colours: list[str], tolerance: float) -> np.ndarray:
    """Degree of each colour word (rows, :data:`COLOUR_SYMBOLS`) for each block colour (columns)."""
    out = np.full((len(COLOUR_SYMBOLS), len(colours)), MIN_DEGREE)
    for i, word in enumerate(COLOUR_SYMBOLS):
        for j, colour in enumerate(colours):
            if colour == word:
                out[i, j] = 1.0
            else:
                out[i, j] = max(MIN_DEGREE, COLOUR_CONFUSION.get((word, colour), 0.0) * tolerance)
    return out


def degrees_from_ranks(
    ranks: dict[str, np.ndarray], colours: list[str], reading: Interpretation = DESCRIBER
) -> np.ndarray:
    """Degrees (len(SYMBOLS), n_blocks) from within-scene ranks, block colours and a reading."""
    s = reading.softness

    def low(u: np.ndarray, threshold: float) -> np.ndarray:
        return _sigmoid((threshold - u) / s)

    def high(u: np.ndarray, threshold: float) -> np.ndarray:
        return _sigmoid((u - 1.0 + threshold) / s)

    tp, tg = reading.position_threshold, reading.geometry_threshold
    position = [low(ranks["u_x"], tp), high(ranks["u_x"], tp), high(ranks["u_y"], tp),
                low(ranks["u_y"], tp)]
    geometry = [low(ranks["u_width"], tg), high(ranks["u_width"], tg), low(ranks["u_height"], tg),
                high(ranks["u_height"], tg), low(ranks["u_size"], tg), high(ranks["u_size"], tg)]
    geometry_rows = np.asarray(geometry) ** reading.geometry_strictness
    rows = np.vstack([np.asarray(position), geometry_rows,
                      colour_degrees(colours, reading.colour_tolerance)])
    return np.clip(rows, MIN_DEGREE, 1.0)


def symbol_degrees(scene: Scene, reading: Interpretation = DESCRIBER) -> np.ndarray:
    """How much each symbol (rows, :data:`SYMBOLS` order) applies to each block (columns)."""
    colours = [block_colour_name(b) for b in scene.blocks]
    return degrees_from_ranks(scene_ranks(scene, reading.image_reliance), colours, reading)


def description_scores(degrees: np.ndarray, symbols: tuple[str, ...]) -> np.ndarray:
    """Each block's fit to a description: the product of its symbols' degrees."""
    rows = [SYMBOLS.index(s) for s in symbols]
    return np.prod(degrees[rows], axis=0)


# ----------------------------------------------------------------------------- enumeration


def candidate_symbol_sets(max_symbols: int = MAX_SYMBOLS) -> list[tuple[str, ...]]:
    """Every set of 1..max_symbols symbols with no two opposites, in lexicon order."""
    opposite = {frozenset(p) for p in OPPOSITES}
    out = []
    for k in range(1, max_symbols + 1):
        for combo in itertools.combinations(SYMBOLS, k):
            if not any(frozenset(p) in opposite for p in itertools.combinations(combo, 2)):
                out.append(combo)
    return out


@dataclass(frozen=True)
class Candidate:
    """A symbol set usable for one block, with its kind."""

    symbols: tuple[str, ...]
    block: int
    kind: str


def _plausible(scores: np.ndarray) -> np.ndarray:
    """Blocks (last axis) whose score is within :data:`PLAUSIBLE_RATIO` of the best."""
    return scores >= PLAUSIBLE_RATIO * scores.max(axis=-1, keepdims=True)


def _word_fits(degrees_s: np.ndarray, block: int, competitors: np.ndarray, graded: bool) -> bool:
    """A word fits a block if it applies outright or (a graded word) singles it out among the
    competitors, as ``right`` does for the rightmost red block in ``red right``."""
    if degrees_s[block] >= 0.5:
        return True
    if not graded or not competitors[block]:
        return False  # a superlative picks among the blocks the other words leave, this one too
    others = degrees_s[competitors & (np.arange(degrees_s.size) != block)]
    return others.size > 0 and degrees_s[block] >= 2.0 * others.max() and degrees_s[block] >= 0.02


def classify_candidates(degrees: np.ndarray, sets: list[tuple[str, ...]]) -> list[Candidate]:
    """Every (set, block) pair a person could use, classified minimal/over-specific/ambiguous."""
    n_blocks = degrees.shape[1]
    log_deg = np.log(degrees)
    indicator = np.zeros((len(sets), len(SYMBOLS)))
    for k, combo in enumerate(sets):
        indicator[k, [SYMBOLS.index(s) for s in combo]] = 1.0
    scores = np.exp(indicator @ log_deg)  # (n_sets, n_blocks), vectorised products
    plausible = _plausible(scores)
    index = {combo: k for k, combo in enumerate(sets)}
    unique_for = {
        k: int(np.argmax(plausible[k])) for k in range(len(sets)) if plausible[k].sum() == 1
    }
    out = []
    for k, combo in enumerate(sets):
        for block in map(int, np.nonzero(plausible[k])[0]):
            if not _all_words_fit(degrees, combo, block, plausible, index, n_blocks):
                continue
            out.append(Candidate(combo, block, _kind(combo, block, k, unique_for, index)))
    return out


def _all_words_fit(
    degrees: np.ndarray, combo: tuple[str, ...], block: int, plausible: np.ndarray,
    index: dict[tuple[str, ...], int], n_blocks: int,
) -> bool:
    for s in combo:
        rest = tuple(w for w in combo if w != s)
        competitors = plausible[index[rest]] if rest else np.ones(n_blocks, dtype=bool)
        graded = s not in COLOUR_SYMBOLS
        if not _word_fits(degrees[SYMBOLS.index(s)], block, competitors, graded):
            return False
    return True


def _kind(combo: tuple[str, ...], block: int, k: int, unique_for: dict[int, int],
          index: dict[tuple[str, ...], int]) -> str:
    if unique_for.get(k) != block:
        return "ambiguous"
    for r in range(1, len(combo)):
        for sub in itertools.combinations(combo, r):
            if unique_for.get(index[sub]) == block:
                return "over-specific"
    return "minimal"


# ----------------------------------------------------------------------------- sampling


def description_count(scene: Scene) -> int:
    """How many descriptions an environment gets (more for the large category-5 ones)."""
    return LARGE_ENVIRONMENT_DESCRIPTIONS if scene.category == 5 else DESCRIPTIONS_PER_ENVIRONMENT


def _rng(seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(name.encode())])


def _quotas(n_blocks: int, total: int, rng: np.random.Generator) -> np.ndarray:
    quotas = np.full(n_blocks, total // n_blocks)
    quotas[rng.permutation(n_blocks)[: total % n_blocks]] += 1
    return quotas


def _draw(pool: list[Candidate], kind: str, rng: np.random.Generator) -> Candidate:
    weights = np.array([LENGTH_WEIGHTS[kind].get(len(c.symbols), 0.05) for c in pool]) + 1e-3
    return pool[int(rng.choice(len(pool), p=weights / weights.sum()))]


def _pick_one(candidates: list[Candidate], taken: set[tuple[str, ...]],
              rng: np.random.Generator) -> Candidate | None:
    """One new description for a block: a kind by :data:`KIND_SHARES`, then a set of that kind
    not yet used in the environment (shorter ones likelier); None if none is left."""
    pools = {k: [c for c in candidates if c.kind == k and c.symbols not in taken]
             for k in KIND_SHARES}
    kinds = list(KIND_SHARES)
    p = np.array([KIND_SHARES[k] * bool(pools[k]) for k in kinds])
    if p.sum() == 0:
        return None
    kind = kinds[int(rng.choice(len(kinds), p=p / p.sum()))]
    return _draw(pools[kind], kind, rng)


def _pick_distinct(by_block: list[list[Candidate]], quotas: np.ndarray,
                   rng: np.random.Generator) -> list[Candidate]:
    """Descriptions for every block, round robin, each text used once per environment; a block
    whose sets run out hands the rest of its quota to the block with the most left."""
    remaining = quotas.copy()
    taken: set[tuple[str, ...]] = set()
    picked: list[Candidate] = []
    while remaining.sum() > 0:
        for block in np.nonzero(remaining)[0]:
            choice = _pick_one(by_block[block], taken, rng)
            if choice is None:
                _hand_over(by_block, remaining, int(block), taken)
                continue
            taken.add(choice.symbols)
            picked.append(choice)
            remaining[block] -= 1
    return picked


def _hand_over(by_block: list[list[Candidate]], remaining: np.ndarray, block: int,
               taken: set[tuple[str, ...]]) -> None:
    left = np.array([len({c.symbols for c in cs} - taken) for cs in by_block])
    left[block] = 0
    if left.max() <= 0:
        raise ValueError("the scene has too few distinct descriptions for the count asked")
    remaining[int(np.argmax(left))] += remaining[block]
    remaining[block] = 0


def generate_descriptions(scene: Scene, seed: int = DESCRIPTION_SEED,
                          count: int | None = None) -> list[Description]:
    """The seeded descriptions of one scene, distinct, several per block, ids ``<scene>-d01``."""
    name = scene.name or "scene"
    rng = _rng(seed, name)
    degrees = symbol_degrees(scene, DESCRIBER)
    candidates = classify_candidates(degrees, candidate_symbol_sets())
    total = description_count(scene) if count is None else count
    by_block = [[c for c in candidates if c.block == b] for b in range(len(scene.blocks))]
    for block, mine in zip(scene.blocks, by_block, strict=True):
        if not mine:
            raise ValueError(f"{name}: block {block.id!r} has no usable description")
    try:
        picked = _pick_distinct(by_block, _quotas(len(scene.blocks), total, rng), rng)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc} ({total})") from None
    order = rng.permutation(len(picked))
    return [
        Description(f"{name}-d{i + 1:02d}", name, picked[j].symbols,
                    scene.blocks[picked[j].block].id)
        for i, j in enumerate(order)
    ]


def generate_all(seed: int = DESCRIPTION_SEED) -> dict[str, list[Description]]:
    """Descriptions of all 22 paper environments, by environment name."""
    out = {}
    for path in paper_scene_paths():
        scene = load_scene(path)
        out[scene.name or path.stem] = generate_descriptions(scene, seed)
    return out


def descriptions_to_json(descriptions: dict[str, list[Description]],
                         seed: int = DESCRIPTION_SEED) -> dict[str, Any]:
    """The committed file's content."""
    return {
        "synthetic": True,
        "generator": "sim.descriptions",
        "seed": seed,
        "environments": {n: [d.to_dict() for d in ds] for n, ds in descriptions.items()},
    }


def descriptions_text(descriptions: dict[str, list[Description]],
                      seed: int = DESCRIPTION_SEED) -> str:
    """The committed file's text: valid JSON with one description per line."""
    data = descriptions_to_json(descriptions, seed)
    head = {k: v for k, v in data.items() if k != "environments"}
    lines = ["{" + json.dumps(head)[1:-1] + ', "environments": {']
    envs = list(data["environments"].items())
    for i, (name, records) in enumerate(envs):
        lines.append(f" {json.dumps(name)}: [")
        lines += [f"  {json.dumps(r)}," for r in records[:-1]] + [f"  {json.dumps(records[-1])}"]
        lines.append(" ]," if i < len(envs) - 1 else " ]")
    return "\n".join([*lines, "}}"]) + "\n"


def load_descriptions(path: Path = DESCRIPTIONS_PATH) -> dict[str, list[Description]]:
    """The committed descriptions, validated against the lexicon, by environment name."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path} does not exist; run `python -m sim.descriptions`") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON: {exc}") from None
    lexicon = load_lexicon()
    environments = data.get("environments") if isinstance(data, dict) else None
    if not isinstance(environments, dict):
        raise ValueError(f"{path}: expected an object with an 'environments' mapping")
    out: dict[str, list[Description]] = {}
    for name, records in environments.items():
        out[name] = [_parse_record(name, r, lexicon, path) for r in records]
    return out


def _parse_record(name: str, record: Any, lexicon: Any, path: Path) -> Description:
    try:
        symbols = lexicon.parse(record["description"])
        return Description(str(record["id"]), name, symbols, str(record["intended"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {name}: bad description record {record!r:.120}: {exc}") from None


def write_descriptions(path: Path = DESCRIPTIONS_PATH, seed: int = DESCRIPTION_SEED) -> Path:
    """Regenerate the committed descriptions file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(descriptions_text(generate_all(seed), seed), encoding="utf-8")
    return path


# ----------------------------------------------------------------------------- relations

RELATIONAL_DESCRIPTIONS_PATH = Path(__file__).with_name("data") / "relational_descriptions.json"
RELATIONAL_SCENES_DIR = Path(__file__).with_name("scenes") / "relational"
RELATIONS = ("next_to", "left_of", "right_of", "behind", "in_front_of", "on")
NEAR = 0.17  # metres between centres: farther than this, nobody says "next to" or "left of"
NEXT_TO_RATIO = 1.4  # "next to" l: l is at most this factor farther than o's nearest block
SIDE_MARGIN = 0.03  # metres: the least offset that counts as "left of" / "behind"
RELATIONAL_PER_TARGET = 2


def relational_scene_paths() -> list[Path]:
    """The relational scenes (``sim/scenes/relational/r*.json``), in name order."""
    return sorted(RELATIONAL_SCENES_DIR.glob("r*.json"))


def relation_degrees(
    scene: Scene, relation: str, noise: np.ndarray | None = None, softness: float = 0.01
) -> np.ndarray:
    """D[o, l]: how much "o <relation> l" holds in ``scene``'s ground truth (0 on the diagonal).

    Positions are the blocks' centres on the table (metres; +y points away from the camera, so
    "behind" is larger y); ``noise`` (n_blocks, 2) jitters them, as one look of an annotator.
    ``on`` holds for a block standing on another (the scene's ``on`` field).
    """
    n = len(scene.blocks)
    xy = np.array([b.position for b in scene.blocks], dtype=float)
    if noise is not None:
        xy = xy + noise
    if relation == "on":
        ids = scene.block_ids
        out = np.full((n, n), MIN_DEGREE)
        for i, b in enumerate(scene.blocks):
            if b.on is not None:
                out[i, ids.index(b.on)] = 1.0
        return out
    with np.errstate(over="ignore"):  # far pairs saturate the sigmoids at 0
        return _planar_degrees(scene, relation, xy, softness)


def _planar_degrees(scene: Scene, relation: str, xy: np.ndarray, softness: float) -> np.ndarray:
    """:func:`relation_degrees` of the relations between blocks side by side on the table."""
    dx, dy = xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1]
    d = np.hypot(dx, dy)
    np.fill_diagonal(d, 1e3)  # no block is near itself
    stacked = np.array([[a.on == b.id or b.on == a.id for b in scene.blocks] for a in scene.blocks])
    near = _sigmoid((NEAR - d) / (2 * softness))
    if relation == "next_to":
        nearest = d.min(axis=1, keepdims=True)
        out = near * _sigmoid((NEXT_TO_RATIO - d / np.maximum(nearest, 1e-6)) / 0.1)
    elif relation in ("left_of", "right_of", "behind", "in_front_of"):
        offset = {"left_of": -dx, "right_of": dx, "behind": dy, "in_front_of": -dy}[relation]
        across = np.abs(dy if relation in ("left_of", "right_of") else dx)
        out = near * _sigmoid((offset - SIDE_MARGIN) / softness) * _sigmoid(
            (np.abs(offset) - across) / (2 * softness)
        )
    else:
        raise ValueError(f"unknown relation {relation!r}; known: {', '.join(RELATIONS)}")
    out = np.where(stacked, MIN_DEGREE, out)
    np.fill_diagonal(out, 0.0)
    return np.clip(out, 0.0, 1.0)


def relational_scores(
    word_scores: Callable[[tuple[str, ...]], np.ndarray],
    degrees: np.ndarray,
    referent: tuple[str, ...],
    landmark: tuple[str, ...],
) -> np.ndarray:
    """Each block's fit to ``referent relation landmark``: its fit to the referent words times
    the relation's degree to the best-fitting plausible landmark (``word_scores`` reads words)."""
    lm = word_scores(landmark)
    plausible = lm >= PLAUSIBLE_RATIO * lm.max()
    relation = (degrees * np.where(plausible, lm / lm.max(), 0.0)[None, :]).max(axis=1)
    ref = word_scores(referent) if referent else np.ones(len(lm))
    return ref * np.maximum(relation, MIN_DEGREE)


def _shortest_unique_plain(degrees: np.ndarray, sets: list[tuple[str, ...]]) -> dict[int, int]:
    """Per block: the length of its shortest description that singles it out (if any)."""
    out: dict[int, int] = {}
    for c in classify_candidates(degrees, sets):
        if c.kind == "minimal":
            out[c.block] = min(out.get(c.block, 99), len(c.symbols))
    return out


def generate_relational_descriptions(scene: Scene) -> list[Description]:
    """Relational descriptions of ``scene`` from its ground truth: for each block, the shortest
    ``[colour] relation landmark-words`` (1-2 landmark words) under which the describer's
    reading singles the block out, up to :data:`RELATIONAL_PER_TARGET` per block."""
    degrees = symbol_degrees(scene)
    sets = candidate_symbol_sets(2)

    def word_scores(words: tuple[str, ...]) -> np.ndarray:
        return description_scores(degrees, words)

    name = scene.name or "scene"
    out: list[Description] = []
    for t, block in enumerate(scene.blocks):
        found: list[tuple[int, tuple[str, ...]]] = []
        for relation in RELATIONS:
            rel = relation_degrees(scene, relation)
            for referent in ((), (block_colour_name(block),)):
                if referent and referent[0] not in COLOUR_SYMBOLS:
                    continue
                for landmark in sets:
                    lm = word_scores(landmark)
                    if lm.max() < 0.5 or _plausible(lm).sum() != 1:
                        continue  # the describer names one definite landmark
                    scores = relational_scores(word_scores, rel, referent, landmark)
                    if np.flatnonzero(_plausible(scores)).tolist() == [t] and rel[t].max() >= 0.5:
                        found.append((len(referent) + 1 + len(landmark),
                                      (*referent, relation, *landmark)))
        for _, words in sorted(found)[:RELATIONAL_PER_TARGET]:
            out.append(Description(f"{name}-r{len(out):02d}", name, words, block.id))
    return out


def relational_report(scene: Scene, descriptions: list[Description]) -> dict[str, int]:
    """How many blocks have a relational description, and for how many it is shorter than
    (or as short as) the shortest plain description that singles the block out."""
    plain = _shortest_unique_plain(symbol_degrees(scene), candidate_symbol_sets())
    best: dict[str, int] = {}
    for d in descriptions:
        best[d.intended] = min(best.get(d.intended, 99), len(d.symbols))
    ids = scene.block_ids
    return {
        "blocks": len(ids),
        "with_relational": len(best),
        "no_plain_description": sum(1 for b in best if ids.index(b) not in plain),
        "relational_shorter": sum(
            1 for b, n in best.items() if ids.index(b) in plain and n < plain[ids.index(b)]
        ),
        "relational_as_short": sum(
            1 for b, n in best.items() if ids.index(b) in plain and n == plain[ids.index(b)]
        ),
    }


def write_relational_descriptions(path: Path = RELATIONAL_DESCRIPTIONS_PATH) -> Path:
    """Regenerate the committed relational descriptions file (one record a line)."""
    generated = {}
    for scene_path in relational_scene_paths():
        scene = load_scene(scene_path)
        generated[scene.name or scene_path.stem] = generate_relational_descriptions(scene)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = descriptions_text(generated).replace('"seed": 2016', '"seed": null')
    path.write_text(text.replace('"sim.descriptions"', '"sim.descriptions (relational)"'), "utf-8")
    return path


def load_relational_descriptions(
    path: Path = RELATIONAL_DESCRIPTIONS_PATH,
) -> dict[str, list[Description]]:
    """The committed relational descriptions, validated against the lexicon."""
    return load_descriptions(path)


if __name__ == "__main__":
    import sys

    if sys.argv[1:] == ["--relational"]:
        print(f"wrote {write_relational_descriptions()}")
    else:
        print(f"wrote {write_descriptions()}")
