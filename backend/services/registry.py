"""The model registry: the served model held in memory and swapped atomically by reference.

A request reads :attr:`ModelRegistry.current` once and uses that object to the end, so a swap
in the middle of a request never mixes two models, and the response names the version used.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from sqlalchemy.orm import Session, sessionmaker

from annotation_db.queries import active_model_version
from backend.identification.model import IdentificationModel


@dataclass(frozen=True)
class ServedModel:
    """A fitted model and the stored version name that identifies it."""

    version: str
    model: IdentificationModel


class ModelRegistry:
    """Holds the current :class:`ServedModel`; readers never lock, writers swap one reference."""

    def __init__(self) -> None:
        self._current: ServedModel | None = None
        self._swap_lock = threading.Lock()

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

    def load_active(self, factory: sessionmaker[Session]) -> bool:
        """Serve the store's active version if it differs from the current one; True if swapped.

        Lets every replica pick up a model another one trained, without a restart.
        """
        with factory() as session:
            row = active_model_version(session)
            if row is None or row.version == self.version:
                return False
            model = IdentificationModel.from_dict(row.parameters)
            version = row.version
        self.swap(ServedModel(version, model))
        return True
