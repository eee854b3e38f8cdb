"""The rules of a player's description (the describe round), shared by ``POST /api/descriptions``
and the admin import: lexicon words, at most one relation word, the landmark words after it.
"""

from __future__ import annotations

from collections.abc import Sequence

from backend.identification.lexicon import DescriptionError, Lexicon, StructuredDescription

#: Lexicon words (referent and landmark together) in one description.
MAX_SYMBOLS = 4
#: Words in one description: the lexicon words and at most one relation word.
MAX_WORDS = MAX_SYMBOLS + 1

UNKNOWN_WORDS = "word(s) {unknown} are not in the lexicon; use only these: {listing}"
WORD_COUNT = "a description has 1-{most} lexicon words{relation}; the lexicon is {listing}"


class DescriptionRejected(ValueError):
    """A description does not follow the lexicon's rules; the message says what to change."""


def listing(lexicon: Lexicon) -> str:
    """The lexicon's words, then its relation words, as one readable line."""
    words = ", ".join(lexicon.symbols)
    if not lexicon.relations:
        return words
    return f"{words}; relations: {', '.join(lexicon.relations)}"


def check_description(words: Sequence[str], lexicon: Lexicon) -> StructuredDescription:
    """Parse the words as clicked into referent, relation and landmark (repeats in a part
    dropped, order kept); raises :class:`DescriptionRejected` naming what is wrong."""
    known = set(lexicon.symbols) | set(lexicon.relations)
    unknown = [w for w in words if not isinstance(w, str) or w not in known]
    if unknown:
        names = ", ".join(repr(w) for w in dict.fromkeys(map(str, unknown)))
        raise DescriptionRejected(UNKNOWN_WORDS.format(unknown=names, listing=listing(lexicon)))
    if not words:
        raise DescriptionRejected(_word_count(lexicon))
    try:
        parsed = lexicon.parse_description(list(words))
    except DescriptionError as exc:
        raise DescriptionRejected(str(exc)) from None
    if not 1 <= len(parsed.referent) + len(parsed.landmark) <= MAX_SYMBOLS:
        raise DescriptionRejected(_word_count(lexicon))
    return parsed


def _word_count(lexicon: Lexicon) -> str:
    relation = " and at most one relation word" if lexicon.relations else ""
    return WORD_COUNT.format(most=MAX_SYMBOLS, relation=relation, listing=listing(lexicon))


def task_text(description: StructuredDescription, lexicon: Lexicon) -> str:
    """The task's normalised description: each part's words in lexicon order, so ``green left``
    and ``left green`` are one task, and ``red next_to blue`` keeps its landmark after the
    relation (``blue next_to red`` is another task)."""

    def ordered(words: tuple[str, ...]) -> list[str]:
        return sorted(words, key=lexicon.index)

    if description.relation is None:
        return " ".join(ordered(description.referent))
    return " ".join(
        [*ordered(description.referent), description.relation, *ordered(description.landmark)]
    )
