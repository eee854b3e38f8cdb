"""The lexicon (symbols and their feature groups, from a TOML data file) and description parsing."""

from __future__ import annotations

import difflib
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

DEFAULT_LEXICON_PATH = Path(__file__).with_name("lexicon.toml")
#: The paper lexicon with the geometry words also grounded in the 3D features.
LEXICON_3D_PATH = Path(__file__).with_name("lexicon_3d.toml")
_SEPARATORS = re.compile(r"[\s,]+")
_SYMBOL_NAME = re.compile(r"^[a-z][a-z0-9_]*$")

EMPTY_DESCRIPTION = "the description is empty; give one or more lexicon symbols, e.g. 'green left'"


class LexiconError(ValueError):
    """The lexicon file is malformed."""


class DescriptionError(ValueError):
    """A description cannot be parsed."""


class UnknownSymbolError(DescriptionError):
    """A description uses a word that is not in the lexicon."""

    def __init__(self, word: str, lexicon: Lexicon) -> None:
        self.word = word
        self.suggestion = lexicon.closest(word)
        hint = f" Did you mean {self.suggestion!r}?" if self.suggestion else ""
        super().__init__(
            f"unknown symbol {word!r}.{hint} The lexicon is: {', '.join(lexicon.symbols)}"
            + (f"; relations: {', '.join(lexicon.relations)}" if lexicon.relations else "")
        )


@dataclass(frozen=True)
class StructuredDescription:
    """A parsed description: referent symbols, and optionally one relation and its landmark.

    ``red next_to blue`` has referent ``("red",)``, relation ``"next_to"`` and landmark
    ``("blue",)``; a plain description has ``relation=None`` and an empty landmark.
    """

    referent: tuple[str, ...]
    relation: str | None = None
    landmark: tuple[str, ...] = ()

    @property
    def is_relational(self) -> bool:
        """Whether the description has a relation."""
        return self.relation is not None

    @property
    def words(self) -> tuple[str, ...]:
        """The canonical word sequence: referent, relation, landmark."""
        if self.relation is None:
            return self.referent
        return (*self.referent, self.relation, *self.landmark)

    def key(self) -> tuple[str, ...]:
        """An order-free key: sorted symbols for plain descriptions, sorted per part otherwise."""
        if self.relation is None:
            return tuple(sorted(self.referent))
        return (*sorted(self.referent), self.relation, *sorted(self.landmark))


@dataclass(frozen=True)
class Lexicon:
    """Symbols in a fixed order, each mapped to the name of its (primary) feature group.

    ``extra`` holds further groups of symbols grounded in more than one (a list in the file,
    e.g. ``tall = ["shape", "height_3d"]``); :meth:`groups_of` gives all of a symbol's groups.
    """

    groups: dict[str, str]
    extra: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: relation word -> its pairwise feature groups (backend/identification/relations.py)
    relations: dict[str, tuple[str, ...]] = field(default_factory=dict)

    @property
    def symbols(self) -> tuple[str, ...]:
        """The symbols in file order."""
        return tuple(self.groups)

    def index(self, symbol: str) -> int:
        """Position of ``symbol`` in :attr:`symbols`."""
        return self.symbols.index(symbol)

    def group(self, symbol: str) -> str:
        """The (primary) feature group of ``symbol``."""
        return self.groups[symbol]

    def groups_of(self, symbol: str) -> tuple[str, ...]:
        """Every feature group of ``symbol``, the primary one first."""
        return (self.groups[symbol], *self.extra.get(symbol, ()))

    def closest(self, word: str) -> str | None:
        """The lexicon symbol that looks most like ``word``, if any is close."""
        words = (*self.symbols, *self.relations)
        matches = difflib.get_close_matches(word.lower(), words, n=1, cutoff=0.5)
        return matches[0] if matches else None

    def parse(self, text: str | Sequence[str]) -> tuple[str, ...]:
        """Parse a description into its symbols (lower-cased, duplicates dropped, order kept).

        Words are separated by spaces or commas and compared case-insensitively. Raises
        :class:`UnknownSymbolError` for a word outside the lexicon and :class:`DescriptionError`
        for an empty description. A relational description comes back as its canonical words
        (referent, relation, landmark; :meth:`parse_description` gives the parts).
        """
        return self.parse_description(text).words

    def parse_description(self, text: str | Sequence[str]) -> StructuredDescription:
        """Parse a description into referent symbols, relation and landmark symbols.

        At most one relation word may appear; the words before it describe the referent (none
        is fine: ``on red``), the words after it the landmark (at least one).
        """
        words = _split_words(text)
        if not words:
            raise DescriptionError(EMPTY_DESCRIPTION)
        for word in words:
            if word not in self.groups and word not in self.relations:
                raise UnknownSymbolError(word, self)
        at = [i for i, w in enumerate(words) if w in self.relations]
        if not at:
            return StructuredDescription(_unique(words))
        if len(at) > 1:
            raise DescriptionError(
                f"the description has {len(at)} relations ({', '.join(words[i] for i in at)}); "
                "use at most one, e.g. 'red next_to blue'"
            )
        relation = words[at[0]]
        landmark = _unique(words[at[0] + 1 :])
        if not landmark:
            raise DescriptionError(
                f"the relation {relation!r} needs landmark words after it, "
                f"e.g. 'red {relation} blue'"
            )
        return StructuredDescription(_unique(words[: at[0]]), relation, landmark)

    def relations_to_dict(self) -> dict[str, list[str]]:
        """JSON-ready relation-to-pairwise-groups mapping."""
        return {r: list(g) for r, g in self.relations.items()}

    def to_dict(self) -> dict[str, str | list[str]]:
        """JSON-ready symbol-to-group mapping (a list for a symbol with several groups)."""
        return {
            s: list(self.groups_of(s)) if s in self.extra else g for s, g in self.groups.items()
        }


def _unique(words: Sequence[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(words))


def _split_words(text: str | Sequence[str]) -> list[str]:
    if isinstance(text, str):
        parts = _SEPARATORS.split(text)
    else:
        parts = [w for item in text for w in _SEPARATORS.split(str(item))]
    return [p.lower() for p in parts if p]


def lexicon_from_mapping(
    groups: dict[str, object], source: str = "lexicon", relations: dict[str, object] | None = None
) -> Lexicon:
    """Build a validated :class:`Lexicon` from a symbol-to-group mapping (and relations)."""
    from backend.identification.features import FEATURE_GROUPS

    if not groups:
        raise LexiconError(f"{source}: the [symbols] table is empty")
    clean: dict[str, str] = {}
    extra: dict[str, tuple[str, ...]] = {}
    for symbol, value in groups.items():
        if not isinstance(symbol, str) or not _SYMBOL_NAME.match(symbol):
            raise LexiconError(
                f"{source}: symbol {symbol!r} must be lower-case letters, digits or '_'"
            )
        names = value if isinstance(value, list | tuple) else [value]
        if not names or len(set(map(str, names))) != len(names):
            raise LexiconError(
                f"{source}: symbol {symbol!r} needs one feature group or a list of distinct ones"
            )
        checked: list[str] = []
        for group in names:
            if not isinstance(group, str) or group not in FEATURE_GROUPS:
                raise LexiconError(
                    f"{source}: symbol {symbol!r} has feature group {group!r}; "
                    f"known groups: {', '.join(FEATURE_GROUPS)}"
                )
            checked.append(group)
        clean[symbol] = checked[0]
        if len(checked) > 1:
            extra[symbol] = tuple(checked[1:])
    return Lexicon(clean, extra, relations_from_mapping(relations or {}, source, clean))


def relations_from_mapping(
    relations: dict[str, object], source: str = "lexicon", symbols: dict[str, str] | None = None
) -> dict[str, tuple[str, ...]]:
    """Validate a relation-to-pairwise-groups mapping (the ``[relations]`` table)."""
    from backend.identification.relations import PAIR_GROUPS

    if not isinstance(relations, dict):
        raise LexiconError(f'{source}: [relations] must be a table of `word = ["group", ...]`')
    clean: dict[str, tuple[str, ...]] = {}
    for word, value in relations.items():
        if not isinstance(word, str) or not _SYMBOL_NAME.match(word):
            raise LexiconError(
                f"{source}: relation {word!r} must be lower-case letters, digits or '_'"
            )
        if symbols and word in symbols:
            raise LexiconError(f"{source}: {word!r} is both a symbol and a relation")
        names = value if isinstance(value, list | tuple) else [value]
        bad = [g for g in names if not isinstance(g, str) or g not in PAIR_GROUPS]
        if not names or bad or len(set(names)) != len(names):
            raise LexiconError(
                f"{source}: relation {word!r} needs distinct pairwise groups from "
                f"{', '.join(PAIR_GROUPS)}; got {value!r}"
            )
        clean[word] = tuple(str(g) for g in names)
    return clean


def load_lexicon(path: str | Path | None = None) -> Lexicon:
    """Read a lexicon TOML file (default: the bundled paper lexicon)."""
    path = Path(path) if path is not None else DEFAULT_LEXICON_PATH
    return _load_lexicon_cached(str(path.resolve()))


@lru_cache(maxsize=8)
def _load_lexicon_cached(path: str) -> Lexicon:
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise LexiconError(f"lexicon file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise LexiconError(f"lexicon file {path} is not valid TOML: {exc}") from None
    symbols = data.get("symbols")
    if not isinstance(symbols, dict):
        raise LexiconError(
            f'lexicon file {path} needs a [symbols] table of `word = "group"` lines '
            '(or `word = ["group", ...]` for several groups)'
        )
    return lexicon_from_mapping(symbols, source=path, relations=data.get("relations"))
