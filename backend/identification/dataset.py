"""Identifications (people's answers), target distributions (paper section IV-B) and datasets.

A dataset holds environments by name and a list of :class:`Identification`: one annotator's
selection of objects for one (environment, description). Each identification is its own data
point, as in the paper (660 descriptions x 10 annotators = 6600).
"""

from __future__ import annotations

import json
from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from backend.identification.environment import Environment, InvalidEnvironmentError

#: Probability mass of every object the annotator did not select (paper section IV-B).
TARGET_FLOOR = 0.005

DATASET_FORMAT = "deixis.dataset"


class DatasetError(ValueError):
    """A dataset or dataset file is malformed; the message says where and how to fix it."""


class EmptySelectionError(DatasetError):
    """An identification selects no object; every identification must select at least one."""


@dataclass(frozen=True)
class Identification:
    """One annotator's answer to one (environment, description)."""

    environment: str
    description: tuple[str, ...]
    selected: tuple[str, ...]
    annotator: str = ""
    synthetic: bool = False

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready representation."""
        return {
            "environment": self.environment,
            "description": list(self.description),
            "selected": list(self.selected),
            "annotator": self.annotator,
            "synthetic": self.synthetic,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Identification:
        """Inverse of :meth:`to_dict`; raises :class:`DatasetError` on a malformed record."""
        if not isinstance(data, dict):
            raise DatasetError(
                f"an identification must be a JSON object, got {type(data).__name__}"
            )
        missing = [k for k in ("environment", "description", "selected") if k not in data]
        if missing:
            raise DatasetError(f"identification is missing {', '.join(missing)}: {data!r:.200}")
        description = data["description"]
        if isinstance(description, str):
            description = description.split()
        return cls(
            environment=_string(data["environment"], "environment"),
            description=tuple(
                _string(s, "description symbol") for s in _list(description, "description")
            ),
            selected=tuple(_string(s, "selected id") for s in _list(data["selected"], "selected")),
            annotator=_string(data.get("annotator", ""), "annotator"),
            synthetic=bool(data.get("synthetic", False)),
        )


def _string(value: object, what: str) -> str:
    if not isinstance(value, str):
        raise DatasetError(f"{what} must be a string, got {value!r:.80}")
    return value


def _list(value: object, what: str) -> list[Any]:
    if not isinstance(value, list | tuple):
        raise DatasetError(f"{what} must be a list, got {value!r:.80}")
    return list(value)


def selected_mass(
    n_objects: np.ndarray | int, n_selected: np.ndarray | int, floor: float = TARGET_FLOOR
) -> np.ndarray:
    """Target mass of each selected object: (1 - floor * n_unselected) / n_selected (vectorised).

    Raises :class:`ValueError` if the floors of the unselected objects would take all the mass.
    """
    n = np.asarray(n_objects, dtype=np.float64)
    k = np.asarray(n_selected, dtype=np.float64)
    remaining = 1.0 - floor * (n - k)
    if np.any(remaining <= 0):
        raise ValueError(
            f"a floor of {floor} on every unselected object leaves no mass for the selected ones "
            f"(up to {int(np.max(n))} objects); use a smaller floor"
        )
    return remaining / k


def target_distribution(
    object_ids: Sequence[str], selected: Collection[str], floor: float = TARGET_FLOOR
) -> np.ndarray:
    """The paper's target p: ``floor`` on unselected objects, the rest spread over the selected.

    Returns an array of shape (len(object_ids),) in the order of ``object_ids`` that sums to 1.
    Raises :class:`EmptySelectionError` if nothing is selected and :class:`ValueError` naming an
    id that is not one of ``object_ids``.
    """
    chosen = set(selected)
    if not chosen:
        raise EmptySelectionError(
            "the identification selects no object; select at least one object of the environment"
        )
    unknown = sorted(chosen.difference(object_ids))
    if unknown:
        raise ValueError(
            f"selected id(s) {', '.join(map(repr, unknown))} are not objects of the environment "
            f"({', '.join(object_ids)})"
        )
    mask = np.fromiter((o in chosen for o in object_ids), dtype=bool, count=len(object_ids))
    p = np.full(len(object_ids), floor, dtype=np.float64)
    p[mask] = selected_mass(len(object_ids), len(chosen), floor)
    return p


@dataclass
class Dataset:
    """Environments by name and the identifications made in them (validated on creation)."""

    environments: dict[str, Environment]
    identifications: list[Identification] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.environments = dict(self.environments)
        self.identifications = list(self.identifications)
        for name, env in self.environments.items():
            if env.name != name:
                raise DatasetError(f"environment stored under {name!r} is named {env.name!r}")
        for index, ident in enumerate(self.identifications):
            self._validate(index, ident)

    def _validate(self, index: int, ident: Identification) -> None:
        env = self.environments.get(ident.environment)
        where = f"identification {index} ({ident.environment!r}, {' '.join(ident.description)!r})"
        if env is None:
            raise DatasetError(
                f"{where}: unknown environment {ident.environment!r}; add it to the dataset's "
                "environments first"
            )
        if not ident.description:
            raise DatasetError(f"{where}: the description is empty")
        if not ident.selected:
            raise EmptySelectionError(f"{where}: selects no object; select at least one")
        unknown = set(ident.selected).difference(env.object_ids)
        if unknown:
            raise DatasetError(
                f"{where}: selected id(s) {', '.join(sorted(map(repr, unknown)))} are not objects "
                f"of {env.name} ({', '.join(env.object_ids)})"
            )

    def __len__(self) -> int:
        return len(self.identifications)

    @property
    def environment_names(self) -> tuple[str, ...]:
        """Names of the environments in insertion order."""
        return tuple(self.environments)

    def categories(self) -> dict[int | None, list[str]]:
        """Environment names per category (None for environments without one)."""
        out: dict[int | None, list[str]] = {}
        for env in self.environments.values():
            out.setdefault(env.category, []).append(env.name)
        return out

    def subset(self, environment_names: Iterable[str]) -> Dataset:
        """The environments named and every identification made in them."""
        names = set(environment_names)
        unknown = names.difference(self.environments)
        if unknown:
            raise DatasetError(f"unknown environment(s): {', '.join(sorted(unknown))}")
        envs = {n: e for n, e in self.environments.items() if n in names}
        idents = [i for i in self.identifications if i.environment in names]
        return Dataset(envs, idents)

    def targets(self, floor: float = TARGET_FLOOR) -> list[np.ndarray]:
        """Every identification's target distribution, in order."""
        return [
            target_distribution(self.environments[i.environment].object_ids, i.selected, floor)
            for i in self.identifications
        ]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready representation (the dataset file format)."""
        return {
            "format": DATASET_FORMAT,
            "environments": [e.to_dict() for e in self.environments.values()],
            "identifications": [i.to_dict() for i in self.identifications],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Dataset:
        """Inverse of :meth:`to_dict`; raises :class:`DatasetError` on malformed input."""
        if not isinstance(data, dict) or "environments" not in data:
            raise DatasetError(
                'a dataset is a JSON object {"environments": [...], "identifications": [...]}'
            )
        envs: dict[str, Environment] = {}
        for index, record in enumerate(_list(data["environments"], "environments")):
            try:
                env = Environment.from_dict(record)
            except (KeyError, TypeError, ValueError) as exc:
                raise DatasetError(f"environment {index} is malformed: {exc}") from None
            if env.name in envs:
                raise DatasetError(f"environment {env.name!r} appears twice")
            envs[env.name] = env
        records = _list(data.get("identifications", []), "identifications")
        idents = [Identification.from_dict(r) for r in records]
        return cls(envs, idents)

    def save(self, path: str | Path) -> None:
        """Write the dataset as JSON (atomically: a temporary file renamed into place)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict()), encoding="utf-8")
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        """Read a dataset JSON file; raises :class:`DatasetError` naming the file on bad input."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DatasetError(f"dataset file {path} does not exist") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DatasetError(f"dataset file {path} is not valid JSON: {exc}") from None
        try:
            return cls.from_dict(data)
        except (DatasetError, InvalidEnvironmentError) as exc:
            raise DatasetError(f"dataset file {path}: {exc}") from None
