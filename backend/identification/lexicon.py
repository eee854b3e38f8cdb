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
        )


@dataclass(frozen=True)
class Lexicon:
    """Symbols in a fixed order, each mapped to the name of its (primary) feature group.

    ``extra`` holds further groups of symbols grounded in more than one (a list in the file,
    e.g. ``tall = ["shape", "height_3d"]``); :meth:`groups_of` gives all of a symbol's groups.
    """

    groups: dict[str, str]
    extra: dict[str, tuple[str, ...]] = field(default_factory=dict)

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
        matches = difflib.get_close_matches(word.lower(), self.symbols, n=1, cutoff=0.5)
        return matches[0] if matches else None

    def parse(self, text: str | Sequence[str]) -> tuple[str, ...]:
        """Parse a description into its symbols (lower-cased, duplicates dropped, order kept).

        Words are separated by spaces or commas and compared case-insensitively. Raises
        :class:`UnknownSymbolError` for a word outside the lexicon and :class:`DescriptionError`
        for an empty description.
        """
        words = _split_words(text)
        if not words:
            raise DescriptionError(EMPTY_DESCRIPTION)
        symbols: list[str] = []
        for word in words:
            if word not in self.groups:
                raise UnknownSymbolError(word, self)
            if word not in symbols:
                symbols.append(word)
        return tuple(symbols)

    def to_dict(self) -> dict[str, str | list[str]]:
        """JSON-ready symbol-to-group mapping (a list for a symbol with several groups)."""
        return {
            s: list(self.groups_of(s)) if s in self.extra else g for s, g in self.groups.items()
        }


def _split_words(text: str | Sequence[str]) -> list[str]:
    if isinstance(text, str):
        parts = _SEPARATORS.split(text)
    else:
        parts = [w for item in text for w in _SEPARATORS.split(str(item))]
    return [p.lower() for p in parts if p]


def lexicon_from_mapping(groups: dict[str, object], source: str = "lexicon") -> Lexicon:
    """Build a validated :class:`Lexicon` from a symbol-to-group mapping."""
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
    return Lexicon(clean, extra)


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
    return lexicon_from_mapping(symbols, source=path)
