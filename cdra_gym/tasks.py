"""The task vocabulary: every task the project names, once.

A task is what the end effector follows. Its ``name`` ("rhombus", "circle", "track") is the word the
agents, the evaluation, the controllers' runs and the leaderboard use; its ``title`` ("Rhombus") is
the task part of its registered ids (``CDRA-Rhombus-v0``, ``CDRA-Rhombus-<World>-v0``), and
``env_class`` the class in ``cdra_gym.envs.tracking`` that holds it. The evaluation adds one word of
its own, ``HELDOUT``: references of the track task drawn from seeds no training run sees.

>>> from cdra_gym.tasks import TASKS, PAPER_TASKS, EVALUATION_TASKS
>>> [t.title for t in TASKS.values()], PAPER_TASKS
(['Rhombus', 'Circle', 'Track'], ('rhombus', 'circle'))
>>> {name: task.name for name, task in EVALUATION_TASKS.items()}
{'rhombus': 'rhombus', 'circle': 'circle', 'heldout': 'track'}
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["EVALUATION_TASKS", "HELDOUT", "PAPER_TASKS", "TASKS", "TITLES", "Task", "task"]


@dataclass(frozen=True)
class Task:
    """One task of the vocabulary."""

    name: str
    """The word every layer uses for it (lower case)."""
    title: str
    """The task part of its registered ids, CDRA-<title>-v0."""
    env_class: str
    """The env class in ``cdra_gym.envs.tracking`` that holds it."""
    paper: bool
    """One of the paper's two tracking tasks (section 3.1)."""
    summary: str
    """What the end effector follows (one line, for tables)."""

    def reference(self, params, rng: np.random.Generator | None = None) -> np.ndarray:
        """The task's reference for ``params`` (an ArmParams), (N, 2) in m, one point per control
        step: the paper's fixed paths, or for track a random reference drawn from ``rng`` as
        ``CDRA-Track-v0`` draws it with its default arguments (``rng`` required)."""
        from cdra_gym.envs import references as refs

        if self.name == "rhombus":
            return refs.rhombus(params.control_dt)
        if self.name == "circle":
            return refs.circle(params.control_dt)
        if rng is None:
            raise ValueError(f"the {self.name} task draws its reference: pass rng")
        return refs.random_reference(rng, params)


TASKS: dict[str, Task] = {
    t.name: t
    for t in (
        Task("rhombus", "Rhombus", "RhombusEnv", True, "the paper's rhombus, 20 s"),
        Task("circle", "Circle", "CircleEnv", True, "the paper's circle, 20 s"),
        Task("track", "Track", "TrackEnv", False, "any reference; a random one drawn on each reset"),
    )
}
"""Every task, by name, in the order of the pages."""

TITLES: dict[str, Task] = {t.title: t for t in TASKS.values()}
"""The same tasks by the title their ids carry."""

PAPER_TASKS: tuple[str, ...] = tuple(name for name, t in TASKS.items() if t.paper)
"""The paper's tracking tasks."""

HELDOUT = "heldout"
"""The evaluation's held-out random references: the track task on seeds no training run sees."""

EVALUATION_TASKS: dict[str, Task] = {**{name: TASKS[name] for name in PAPER_TASKS}, HELDOUT: TASKS["track"]}
"""The tasks an agent is scored on (the leaderboard's columns in each world) and the task each runs."""


def task(name: str) -> Task:
    """The task called ``name`` (a key of TASKS); ValueError naming the valid ones otherwise."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid: {', '.join(TASKS)}")
    return TASKS[name]
