"""Harder worlds for the CDRA tasks: presets where the backlash and the cable elasticity show.

In the default vertical world gravity keeps every cable loaded on one side of its deadband, so the
pi/3 backlash hardly shows. Each world here is a preset of the existing envs (RhombusEnv,
CircleEnv, TrackEnv: the same task, the same plant, other ArmParams), registered for every task as
``CDRA-<Task>-<World>-v0``. ``WORLDS`` is the one home of their values; the registrations,
``cdra_gym.ENV_IDS`` and the table below are generated from it. ``python -m benchmarks.presets``
measures what each world does (the ringing, the ik-pi baseline, the speed at the corners of the
randomised box) and writes ``docs/presets.md``.

{table}

Arguments given to ``gym.make`` merge over the preset (``make``): ``params`` given as a dict of
field overrides merges over the preset's params, and a field it fixes is no longer drawn by the
preset (``params={{"payload_mass": 0}}`` on a Randomized id keeps the payload at 0); ``randomize``
merges range by range over the preset's ranges (a field given as ``(v, v)`` is pinned at v); an
``ArmParams`` instance is a complete parameter set that replaces the preset's params (refused on a
world that draws fields the user's ``randomize`` does not cover: it would fix them all). ``task``
and ``world`` are the id's own and refused as arguments. Every other argument is the env's own.

>>> import gymnasium as gym, cdra_gym
>>> env = gym.make("CDRA-Rhombus-Horizontal-v0", params={{"payload_mass": 0.1}})
>>> p = env.unwrapped.params
>>> p.gravity, p.payload_mass
(0.0, 0.1)
>>> env = gym.make("CDRA-Track-Randomized-v0")
>>> _, info = env.reset(seed=0)
>>> sorted(env.unwrapped.randomize)
['backlash', 'cable_damping', 'cable_stiffness', 'payload_mass']
>>> env = gym.make("CDRA-Track-Randomized-v0", params={{"payload_mass": 0.0}})
>>> sorted(env.unwrapped.randomize)
['backlash', 'cable_damping', 'cable_stiffness']
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from cdra_gym.envs import tracking
from cdra_gym.envs.cdra_env import CDRAEnv
from cdra_gym.physics import ArmParams
from cdra_gym.tasks import TITLES

__all__ = ["TASKS", "WORLDS", "World", "entry_name", "env_id", "make", "refuse_task_and_world"]

TASKS: dict[str, type[CDRAEnv]] = {title: getattr(tracking, t.env_class) for title, t in TITLES.items()}
"""The task part of an id (CDRA-<Task>-v0) and the env class that holds it (``cdra_gym.tasks``)."""


@dataclass(frozen=True)
class World:
    """A preset: ArmParams overrides and per-reset ranges applied to every task."""

    summary: str
    """What the world is and what shows in it (one sentence, for the tables)."""
    params: Mapping[str, float] = field(default_factory=dict)
    """ArmParams field overrides (the ``params`` argument)."""
    randomize: Mapping[str, tuple] = field(default_factory=dict)
    """Per-reset ranges (the ``randomize`` argument: (low, high) uniform, (low, high, "log"))."""

    def merged(self, kwargs: Mapping[str, Any], name: str = "this world") -> dict[str, Any]:
        """The env arguments: ``kwargs`` merged over this preset (see the module docstring);
        ``name`` (the id) is what an error calls the preset."""
        out = dict(kwargs)
        params, randomize = kwargs.get("params"), kwargs.get("randomize")
        fixed: set[str] = set()
        if params is None:
            out["params"] = dict(self.params)
        elif isinstance(params, Mapping):
            out["params"] = {**self.params, **params}
            fixed = set(params)  # the user's values: the preset no longer draws these fields
        if not self.randomize or not (randomize is None or isinstance(randomize, Mapping)):
            return out  # nothing to merge, or a randomize the env refuses, naming it
        drawn = {k: v for k, v in self.randomize.items() if k not in fixed}
        if isinstance(params, ArmParams):
            left = sorted(set(drawn) - set(randomize or {}))
            if left:
                raise ValueError(
                    f"params: an ArmParams instance fixes every field, but {name} draws {', '.join(left)} on every "
                    f"reset; give params as a dict of the fields to fix (the preset then draws the others), or "
                    f"randomize={{field: (v, v)}} to pin a drawn one"
                )
        out["randomize"] = {**drawn, **(randomize or {})}
        return out


WORLDS: dict[str, World] = {
    "Horizontal": World(
        summary="the arm in a horizontal plane: no weight loads the cables, so the links float inside "
        "the deadband and every reversal of a pulley crosses the full backlash",
        params={"gravity": 0.0},
    ),
    "SoftCable": World(
        summary="the vertical arm on soft, lightly damped cables: the links sag on their cables and "
        "ring for seconds when the pulleys stop",
        params={"cable_stiffness": 50.0, "cable_damping": 0.05},
    ),
    "Randomized": World(
        summary="the vertical arm with payload, cable stiffness, cable damping and backlash drawn on "
        "every reset (stiffness and damping log-uniformly: they span two decades)",
        randomize={
            "payload_mass": (0.0, 0.5),
            "cable_stiffness": (1e3, 1e5, "log"),
            "cable_damping": (10.0, 1e3, "log"),
            "backlash": (0.0, math.pi / 2),
        },
    ),
}
"""The harder worlds, by the name their ids carry (CDRA-<Task>-<World>-v0)."""


def env_id(task: str, world: str | None = None) -> str:
    """The registered id of ``task`` (a key of TASKS) in ``world`` (a key of WORLDS; None: the
    paper's default world)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; valid: {sorted(TASKS)}")
    if world is None:
        return f"CDRA-{task}-v0"
    if world not in WORLDS:
        raise ValueError(f"unknown world {world!r}; valid: {sorted(WORLDS)}")
    return f"CDRA-{task}-{world}-v0"


def make(task: str, world: str, **kwargs: Any) -> CDRAEnv:
    """The env of ``task`` in ``world`` with ``kwargs`` merged over the preset (the module
    docstring says how); ``gym.make(env_id(task, world), **kwargs)`` calls it."""
    name = env_id(task, world)  # unknown names raise ValueError
    return TASKS[task](**WORLDS[world].merged(kwargs, name))


def entry_name(task: str, world: str) -> str:
    """The name of the entry point of CDRA-<task>-<world>-v0, here and in ``cdra_gym.envs.vector``
    (one per id, so that no argument given to ``gym.make`` can change the id's task or world)."""
    env_id(task, world)
    return f"{task.lower()}_{world.lower()}"


def refuse_task_and_world(task: str, world: str, kwargs: Mapping[str, Any]) -> None:
    """ValueError if ``kwargs`` carry ``task`` or ``world``: a preset id fixes both."""
    given = {k: kwargs[k] for k in ("task", "world") if k in kwargs}
    if given:
        args = ", ".join(f"{k}={v!r}" for k, v in given.items())
        try:
            hint = f"; make {env_id(given.get('task', task), given.get('world', world))} instead"
        except ValueError:
            hint = ""
        raise ValueError(f"{args}: {env_id(task, world)} sets its task and world, they are not arguments{hint}")


def _entry(task: str, world: str) -> Any:
    def entry(**kwargs: Any) -> CDRAEnv:
        refuse_task_and_world(task, world, kwargs)
        return make(task, world, **kwargs)

    entry.__name__ = entry.__qualname__ = entry_name(task, world)
    entry.__doc__ = f"The entry point of {env_id(task, world)}: ``make({task!r}, {world!r}, **kwargs)``."
    return entry


# one entry point per id, a module attribute (gymnasium's "module:attribute" entry points)
for _world in WORLDS:
    for _task in TASKS:
        globals()[entry_name(_task, _world)] = _entry(_task, _world)


def _range(bounds: tuple) -> str:
    lo, hi, *scale = bounds
    kind = "log-uniform" if scale and scale[0] == "log" else "uniform"
    return f"{kind} [{lo:.4g}, {hi:.4g}]"


def _cable(w: World) -> str:
    """Link A's cable damping ratio and the pymunk steps per control step (over the corners of
    the randomised box), from ArmParams."""
    base = ArmParams.from_any(dict(w.params))
    corners = [
        base.replace(**dict(zip(w.randomize, c, strict=True)))
        for c in itertools.product(*((b[0], b[1]) for b in w.randomize.values()))
    ]
    ratios = [p.cable_damping_ratio for p in corners]
    steps = [p.pymunk_steps for p in corners]
    if len(corners) == 1:
        return f"{ratios[0]:.3g}, {steps[0]}"
    return f"{min(ratios):.3g} to {max(ratios):.3g}, {min(steps)} to {max(steps)}"


def _table() -> str:
    rows = [
        "| world | ids | params | drawn on every reset | link A damping ratio, pymunk steps | what it is |",
        "|---|---|---|---|---|---|",
    ]
    for name, w in WORLDS.items():
        ids = ", ".join(f"``{env_id(t, name)}``" for t in TASKS)
        params = ", ".join(f"{k}={v:g}" for k, v in w.params.items()) or "-"
        draws = ", ".join(f"{k}: {_range(b)}" for k, b in w.randomize.items()) or "-"
        rows.append(f"| {name} | {ids} | {params} | {draws} | {_cable(w)} | {w.summary} |")
    return "\n".join(rows)


__doc__ = __doc__.format(table=_table())
