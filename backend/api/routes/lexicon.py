"""``GET /api/lexicon``: the symbols a description may use."""

from __future__ import annotations

from fastapi import APIRouter

from backend.api.deps import ServicesDep
from backend.api.schemas import LexiconOut
from backend.identification.lexicon import Lexicon, load_lexicon

router = APIRouter(prefix="/api", tags=["lexicon"])


def serving_lexicon(services: ServicesDep) -> Lexicon:
    """The lexicon of the model serving now (the bundled one before any model exists)."""
    served = services.registry.current
    return served.model.lexicon_ if served is not None else load_lexicon()


@router.get("/lexicon", response_model=LexiconOut)
def lexicon(services: ServicesDep) -> LexiconOut:
    """Every symbol, its (primary) feature group, all its groups, and the relation words."""
    lex = serving_lexicon(services)
    return LexiconOut(
        symbols=list(lex.symbols),
        groups=dict(lex.groups),
        all_groups={s: list(lex.groups_of(s)) for s in lex.symbols},
        relations=list(lex.relations),
    )
