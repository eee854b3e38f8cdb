"""The in-memory catalogue of environments and tasks (static after seeding), read by hot paths."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy.orm import Session, sessionmaker

from annotation_db.queries import all_environments, all_tasks
from annotation_db.training import environment_from_row
from backend.identification.environment import Environment


@dataclass(frozen=True)
class EnvironmentInfo:
    """A stored environment as the API serves it (no image bytes: those stay in the database)."""

    id: str
    category: int | None
    environment: Environment
    image_width: int
    image_height: int
    outlines: tuple[tuple[str, list[list[int]]], ...]

    @property
    def object_ids(self) -> tuple[str, ...]:
        """The objects' ids in the environment's order."""
        return self.environment.object_ids


@dataclass(frozen=True)
class TaskInfo:
    """One task: a description in an environment, and its gold answer if it is a gold task."""

    id: int
    environment_id: str
    description: str
    is_gold: bool
    gold_answer: tuple[str, ...] | None

    @property
    def symbols(self) -> tuple[str, ...]:
        """The description's symbols."""
        return tuple(self.description.split())


@dataclass(frozen=True)
class Catalog:
    """Environments by id and tasks by id."""

    environments: dict[str, EnvironmentInfo]
    tasks: dict[int, TaskInfo]

    @classmethod
    def load(cls, factory: sessionmaker[Session]) -> Catalog:
        """Read every environment and task from the store."""
        with factory() as session:
            environments = {
                row.id: EnvironmentInfo(
                    id=row.id,
                    category=row.category,
                    environment=environment_from_row(row),
                    image_width=row.image_width,
                    image_height=row.image_height,
                    outlines=tuple(zip(row.object_ids, row.outlines, strict=True)),
                )
                for row in all_environments(session)
            }
            tasks = {
                t.id: TaskInfo(
                    id=t.id,
                    environment_id=t.environment_id,
                    description=t.description.text,
                    is_gold=t.is_gold,
                    gold_answer=tuple(t.gold_answer) if t.gold_answer else None,
                )
                for t in all_tasks(session)
            }
        return cls(environments, tasks)

    def task_by_text(self, environment_id: str, description: str) -> TaskInfo | None:
        """The task of ``description`` in ``environment_id``, if it exists."""
        for task in self.tasks.values():
            if task.environment_id == environment_id and task.description == description:
                return task
        return None
