"""The model registry: the served model held in memory and swapped atomically by reference.

A request reads :attr:`ModelRegistry.current` once and uses that object to the end, so a swap
in the middle of a request never mixes two models, and the response names the version used.
"""

from __future__ import annotations

import logging
import threading
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.models import ModelVersion
from annotation_db.queries import active_model_version, active_version_name, all_model_versions
from backend.identification.environment import Environment, InvalidEnvironmentError
from backend.identification.lexicon import DescriptionError
from backend.identification.model import IdentificationModel, ModelFileError

log = logging.getLogger(__name__)
#: Parsed descriptions a served model remembers (the game's texts are few; others are parsed).
MAX_PARSED = 4096


@dataclass(frozen=True)
class ServedModel:
    """A fitted model and the stored version name that identifies it.

    ``symbol_tables`` holds, per environment, every symbol's score contribution under this
    model (``backend.services.identify.symbol_table``); it lives and dies with the version.
    """

    version: str
    model: IdentificationModel
    symbol_tables: weakref.WeakKeyDictionary[Any, Any] = field(
        default_factory=weakref.WeakKeyDictionary, compare=False, repr=False
    )
    _parsed: dict[str, tuple[str, ...]] = field(default_factory=dict, compare=False, repr=False)

    def parse(self, description: str) -> tuple[str, ...]:
        """``description`` parsed by this model's lexicon (remembered; errors are raised)."""
        symbols = self._parsed.get(description)
        if symbols is None:
            symbols = self.model.lexicon_.parse(description)
            if len(self._parsed) < MAX_PARSED:
                self._parsed[description] = symbols
        return symbols

    def proba_if_readable(
        self, environment: Environment, symbols: Sequence[str]
    ) -> np.ndarray | None:
        """P(o | symbols), or None when this model cannot read them there (a relation it has no
        parameters for, or features the environment lacks): stored tasks outlive models."""
        try:
            return self.model.predict_proba(environment, symbols)
        except (DescriptionError, InvalidEnvironmentError):
            return None


class ModelRegistry:
    """Holds the current :class:`ServedModel`; readers never lock, writers swap one reference."""

    def __init__(self) -> None:
        self._current: ServedModel | None = None
        self._swap_lock = threading.Lock()
        self._refused: set[str] = set()

    @property
    def current(self) -> ServedModel | None:
        """The model serving now (None before the first model is trained)."""
        return self._current

    @property
    def version(self) -> str | None:
        """The current model's version name."""
        current = self._current
        return current.version if current is not None else None

    def swap(self, served: ServedModel) -> ServedModel | None:
        """Serve ``served`` from now on; returns the previous model."""
        with self._swap_lock:
            previous, self._current = self._current, served
        return previous

    def load_active(
        self, factory: sessionmaker[Session], say: Callable[[str], None] | None = None
    ) -> bool:
        """Serve the store's active version if it differs from the current one; True if swapped.

        Lets every replica pick up a model another one trained, without a restart. A version
        whose JSON fails verification (corrupted or tampered) is refused and never served: while
        a model serves, it stays and :class:`ModelFileError` is raised (once per version); with
        none yet (start-up), the newest intact version serves and ``say`` tells which.
        """
        with factory() as session:
            # The name first: polling must not read and parse every version's parameters.
            name = active_version_name(session)
            if name is None or name == self.version or name in self._refused:
                return False
            row = active_model_version(session)
            if row is None or row.version == self.version or row.version in self._refused:
                return False
            try:
                served: ServedModel | None = self._verified(row)
            except ModelFileError as exc:
                self._report(row.version, exc, say)
                if self._current is not None:
                    raise
                served = self._newest_intact(all_model_versions(session), say)
        if served is None:
            return False
        self.swap(served)
        return True

    def _verified(self, row: ModelVersion) -> ServedModel:
        try:
            return ServedModel(row.version, IdentificationModel.from_dict(row.parameters))
        except ModelFileError:
            self._refused.add(row.version)
            raise
        except (TypeError, KeyError, ValueError) as exc:
            self._refused.add(row.version)
            raise ModelFileError(f"model version {row.version} is malformed: {exc}") from None

    def _report(self, version: str, exc: Exception, say: Callable[[str], None] | None) -> None:
        message = f"model version {version} in the store is refused: {exc}"
        log.error(message)
        if say is not None:
            say(message)

    def _newest_intact(
        self, rows: Sequence[ModelVersion], say: Callable[[str], None] | None
    ) -> ServedModel | None:
        for row in rows:  # newest first
            if row.version in self._refused:
                continue
            try:
                served = self._verified(row)
            except ModelFileError as exc:
                self._report(row.version, exc, say)
                continue
            if say is not None:
                say(f"serving the newest intact version {row.version} instead")
            return served
        return None
