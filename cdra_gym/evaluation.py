"""Score a policy exactly as the leaderboard scores it.

The leaderboard's evaluation protocol lives here, in the package, and the leaderboard calls it: a
policy scored with ``evaluate_task(policy, "rhombus")`` gets the figures a row of the board would
show, from any directory, with nothing but ``pip install cdra-gym``::

    import numpy as np
    from cdra_gym.evaluation import evaluate

    scores = evaluate(lambda obs: np.zeros(3), "CDRA-Rhombus-v0")  # holds the pulleys (rate mode)
    scores["mse"], scores["rmse_mm"], scores["time_slack_s"]

The protocol: deterministic policies; every policy meets the same env seed (``EVAL_SEED``) and the
same references, in the action mode it names (``action_mode`` or ``action_kwargs`` attribute;
default ``"rate"``, the envs' registered mode); metrics from ``info`` (``pooled_metrics``): the
paper's Eq. 3 MSE in m^2 over both coordinates, RMSE and max error in mm, controller time per step
in ms, and the simulated time spent with a joint on its stop, a cable slack and a cable at its slip
tension. Step 0 (the start) of each episode is excluded.

A policy is any of: a callable ``obs -> action``; a stable-baselines3 model (anything with
``predict(obs, deterministic=True)``); an object with ``reset(env)`` and ``act(obs, info)`` (the
``Agent`` protocol of the project's own controllers).

The task suite: ``TASK_WORLDS`` names the leaderboard's tasks (the paper's rhombus and circle and
the held-out random references, in the paper's world and in each world of
``cdra_gym.envs.presets``) and ``SUITES`` the held-out seeds and lengths of each leaderboard
budget, so ``evaluate_suite(policy, suite="quick")`` gives a whole row of the board.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

import cdra_gym  # noqa: F401  (registers the envs)
from cdra_gym.envs.presets import WORLDS, env_id
from cdra_gym.tasks import EVALUATION_TASKS, HELDOUT

EVAL_SEED = 0
"""Env seed of every evaluation episode (held-out reference i meets seed EVAL_SEED + i)."""
_BASE_TASKS = {name: t.title for name, t in EVALUATION_TASKS.items()}
"""Leaderboard task -> the task part of its env id (``cdra_gym.tasks``)."""
TASK_WORLDS: dict[str, tuple[str, str | None]] = {
    **{base: (base, None) for base in _BASE_TASKS},
    **{f"{base}-{world.lower()}": (base, world) for world in WORLDS for base in _BASE_TASKS},
}
"""Every leaderboard task -> (rhombus, circle or heldout; world of cdra_gym.envs.presets, None: the paper's)."""
TASKS = tuple(TASK_WORLDS)
"""The leaderboard's tasks, in the order of its pages."""


@dataclass(frozen=True)
class Suite:
    """The held-out references of one leaderboard budget (the paper tasks are fixed)."""

    name: str
    heldout_seeds: tuple[int, ...]
    """Seeds of the held-out CDRA-Track-v0 references (never the training draws)."""
    heldout_duration: float
    """Length of each held-out reference, in s."""
    max_steps: int | None = None
    """Cap on episode length in steps (only the tests' suite has one: truncated tasks)."""


SUITES: dict[str, Suite] = {
    "smoke": Suite("smoke", heldout_seeds=(1001,), heldout_duration=5.0),
    "quick": Suite("quick", heldout_seeds=(1001, 1002, 1003), heldout_duration=10.0),
    "full": Suite("full", heldout_seeds=tuple(range(1001, 1011)), heldout_duration=20.0),
    "tiny": Suite("tiny", heldout_seeds=(1001,), heldout_duration=0.25, max_steps=40),
}
"""The suites of the leaderboard's budgets, by name (the published board: the one its page names)."""
METRIC_KEYS = (
    "mse",
    "rmse_mm",
    "max_error_mm",
    "ms_per_step",
    "ms_per_step_p99",
    "steps",
    "time_on_stop_s",
    "time_slack_s",
    "time_at_slip_s",
)
"""The keys of ``pooled_metrics``, the leaderboard's metric names."""


def task_env_id(task: str) -> str:
    """The env id a leaderboard task runs on (``heldout`` tasks: the Track env of their world)."""
    if task not in TASK_WORLDS:
        raise ValueError(f"unknown task {task!r}; valid: {', '.join(TASK_WORLDS)}")
    base, world = TASK_WORLDS[task]
    return env_id(_BASE_TASKS[base], world)


def is_heldout(task: str) -> bool:
    """Whether ``task`` runs the held-out random references (in some world)."""
    if task not in TASK_WORLDS:
        raise ValueError(f"unknown task {task!r}; valid: {', '.join(TASK_WORLDS)}")
    return TASK_WORLDS[task][0] == HELDOUT


def heldout_references(seeds: tuple[int, ...] | list[int], duration: float) -> list[np.ndarray]:
    """The held-out references: CDRA-Track-v0's random reference drawn from each fixed seed."""
    from cdra_gym.envs.references import random_reference
    from cdra_gym.physics import ArmParams

    return [random_reference(np.random.default_rng(s), ArmParams(), duration=duration) for s in seeds]


def _suite(suite: str | Suite) -> Suite:
    if isinstance(suite, Suite):
        return suite
    if suite not in SUITES:
        raise ValueError(f"unknown suite {suite!r}; valid: {', '.join(SUITES)}")
    return SUITES[suite]


# ---------------------------------------------------------------------------- policies
@runtime_checkable
class Agent(Protocol):
    """A controller: ``reset(env)`` at the start of an episode (after ``env.reset``), then
    ``act(obs, info)`` every step, returning an action in ``env.action_space``.

    ``reset`` may read the unwrapped env (its params, action mode and reference) but must not step
    it. An agent that plans pulley angles turns them into an action with the env's inverse map,
    ``env.unwrapped.action_for(pulley_angles)``, which serves every action mode. ``act`` must be
    deterministic given the episode so far (the leaderboard's protocol).
    """

    name: str

    def reset(self, env: gym.Env) -> None: ...

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray: ...


class _Callable:
    """A callable ``obs -> action`` as an Agent."""

    def __init__(self, fn: Callable[[np.ndarray], Any], name: str) -> None:
        self.fn, self.name = fn, name

    def reset(self, env: gym.Env) -> None:
        pass

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return self.fn(obs)


class _Predictor:
    """A stable-baselines3 model (``predict(obs, deterministic=True) -> (action, state)``) as an Agent."""

    def __init__(self, model: Any, name: str) -> None:
        self.model, self.name = model, name

    def reset(self, env: gym.Env) -> None:
        pass

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return self.model.predict(obs, deterministic=True)[0]


def as_agent(policy: Any) -> Agent:
    """``policy`` as an ``Agent``: an object with ``reset`` and ``act`` as it is, an SB3 model (with
    ``predict``) acting deterministically, a callable ``obs -> action`` called with the observation.
    TypeError for anything else. The action mode the policy names (``action_mode``,
    ``action_kwargs``) is kept: ``env_kwargs_of`` reads it."""
    if callable(getattr(policy, "reset", None)) and callable(getattr(policy, "act", None)):
        return policy
    name = str(getattr(policy, "name", None) or type(policy).__name__)
    if callable(getattr(policy, "predict", None)):
        agent: Any = _Predictor(policy, name)
    elif callable(policy):
        agent = _Callable(policy, getattr(policy, "__name__", name))
    else:
        raise TypeError(
            f"cannot evaluate a {type(policy).__name__}: a policy is a callable obs -> action, an SB3 model "
            "(predict) or an object with reset(env) and act(obs, info)"
        )
    for attr in ("action_mode", "action_kwargs"):
        if hasattr(policy, attr):
            setattr(agent, attr, getattr(policy, attr))
    return agent


def env_kwargs_of(policy: Any) -> dict[str, Any]:
    """The env keyword arguments a policy acts in: its ``action_kwargs`` (the mode and its scales, as
    an RL policy was trained), else ``{"action_mode": policy.action_mode}``, else rate mode."""
    kwargs = getattr(policy, "action_kwargs", None)
    if kwargs is not None:
        return dict(kwargs)
    return {"action_mode": getattr(policy, "action_mode", "rate")}


# ---------------------------------------------------------------------------- episodes
_RECORDED = (
    "ee_pos",
    "ref_pos",
    "pulley_angles",
    "joint_angles",
    "cable_tension",
    "joint_on_stop",
    "cable_slack",
    "cable_at_slip",
)
"""The info keys an Episode keeps, one entry per step."""


@dataclass
class Episode:
    """Per-step records of one episode (arrays of shape (T, ...))."""

    time: np.ndarray
    ee_pos: np.ndarray
    ref_pos: np.ndarray
    pulley_angles: np.ndarray
    joint_angles: np.ndarray
    cable_tension: np.ndarray
    actions: np.ndarray
    step_ms: np.ndarray
    joint_on_stop: np.ndarray | None = None
    cable_slack: np.ndarray | None = None
    cable_at_slip: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def metrics(self) -> dict[str, float]:
        """The metrics of this episode alone (see ``pooled_metrics``)."""
        return pooled_metrics([self])

    def safety_times(self) -> dict[str, float]:
        """The simulated time (s) spent with any joint on its stop, any cable slack and any cable at
        its slip tension (the info keys ``joint_on_stop``, ``cable_slack``, ``cable_at_slip``), each
        control step counted with its length, step 0 excluded; the keys of flags not recorded are absent."""
        dt = np.diff(self.time)
        return {
            key: float(dt[np.asarray(flags)[1:].any(axis=1)].sum())
            for key, flags in (
                ("time_on_stop_s", self.joint_on_stop),
                ("time_slack_s", self.cable_slack),
                ("time_at_slip_s", self.cable_at_slip),
            )
            if flags is not None
        }


def pooled_metrics(episodes: list[Episode]) -> dict[str, float]:
    """The metrics of one or more episodes pooled over all their steps: the paper's Eq. 3 MSE (m^2,
    mean over steps and both coordinates), RMSE and max error (mm, Euclidean), controller time per
    step (median and 99th percentile, ms), the steps, and the safety times of ``Episode.safety_times``
    averaged over the episodes (s per episode). Step 0 (the start) of each episode is excluded."""
    if not episodes:
        raise ValueError("pooled_metrics needs at least one episode")
    err = np.concatenate([ep.ref_pos[1:] - ep.ee_pos[1:] for ep in episodes])
    dist = np.linalg.norm(err, axis=1)
    step_ms = np.concatenate([ep.step_ms for ep in episodes])
    safety = [ep.safety_times() for ep in episodes]
    return {
        "mse": float(np.mean(err**2)),
        "rmse_mm": float(np.sqrt(np.mean(dist**2)) * 1e3),
        "max_error_mm": float(dist.max() * 1e3),
        "ms_per_step": float(np.median(step_ms)),
        "ms_per_step_p99": float(np.percentile(step_ms, 99)),
        "steps": int(sum(len(ep.actions) for ep in episodes)),
        **{k: float(np.mean([s[k] for s in safety])) for k in safety[0]},
    }


def run_episode(env: gym.Env, agent: Any, seed: int | None = EVAL_SEED, max_steps: int | None = None) -> Episode:
    """Reset env (with seed) and the policy (``as_agent``), then step until the episode ends (or
    max_steps). The controller's time per step is the wall time of its ``act``."""
    agent = as_agent(agent)
    obs, info = env.reset(seed=seed)
    agent.reset(env)
    rec: dict[str, list] = {k: [info[k]] for k in _RECORDED}
    rec["time"] = [info["time"]]
    actions, step_ms = [], []
    done = False
    while not done:
        t0 = time.perf_counter()
        action = agent.act(obs, info)
        step_ms.append((time.perf_counter() - t0) * 1e3)
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(np.asarray(action, dtype=float))
        for k in _RECORDED:
            rec[k].append(info[k])
        rec["time"].append(info["time"])
        done = terminated or truncated or (max_steps is not None and len(actions) >= max_steps)
    return Episode(
        time=np.array(rec["time"]),
        ee_pos=np.array(rec["ee_pos"]),
        ref_pos=np.array(rec["ref_pos"]),
        pulley_angles=np.array(rec["pulley_angles"]),
        joint_angles=np.array(rec["joint_angles"]),
        cable_tension=np.array(rec["cable_tension"]),
        actions=np.array(actions),
        step_ms=np.array(step_ms),
        joint_on_stop=np.array(rec["joint_on_stop"], dtype=bool),
        cable_slack=np.array(rec["cable_slack"], dtype=bool),
        cable_at_slip=np.array(rec["cable_at_slip"], dtype=bool),
    )


class _Counted(gym.Wrapper):
    """Calls ``on_step(done, total)`` after every step (a progress display)."""

    def __init__(self, env: gym.Env, on_step: Callable[[int, int], None], offset: int, total: int) -> None:
        super().__init__(env)
        self.on_step, self.done, self.total = on_step, offset, total

    def step(self, action):
        out = self.env.step(action)
        self.done += 1
        self.on_step(self.done, self.total)
        return out


# ---------------------------------------------------------------------------- scoring
def run_episodes(
    policy: Any,
    env_id: str,
    *,
    seed: int = EVAL_SEED,
    episodes: int = 1,
    references: list[np.ndarray] | None = None,
    max_steps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    on_step: Callable[[int, int], None] | None = None,
) -> tuple[dict[str, Any], list[Episode]]:
    """``evaluate``, with the recorded episodes beside the metrics."""
    if not isinstance(episodes, int | np.integer) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes must be an int >= 1, got {episodes!r}")
    if max_steps is not None and (not isinstance(max_steps, int | np.integer) or max_steps < 1):
        raise ValueError(f"max_steps must be None or an int >= 1, got {max_steps!r}")
    if not isinstance(seed, int | np.integer) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    agent = as_agent(policy)
    kwargs = env_kwargs_of(policy) if env_kwargs is None else dict(env_kwargs)
    if references is not None:
        if len(references) == 0:
            raise ValueError("references is empty: give at least one reference, or None")
        if episodes not in (1, len(references)):
            raise ValueError(f"episodes={episodes} with {len(references)} references: one episode per reference")
        envs = [gym.make(env_id, reference=np.asarray(r, dtype=float), **kwargs) for r in references]
    else:
        envs = [gym.make(env_id, **kwargs) for _ in range(episodes)]
    lengths = [min(e.unwrapped.reference.shape[0] - 1, max_steps or 10**9) for e in envs]
    recorded, done = [], 0
    try:
        for i, (env, n) in enumerate(zip(envs, lengths, strict=True)):
            run_env = env if on_step is None else _Counted(env, on_step, done, sum(lengths))
            # seed + i: in a randomised world each episode (each held-out reference) meets its own plant
            recorded.append(run_episode(run_env, agent, seed=seed + i, max_steps=max_steps))
            done += n
    finally:
        for env in envs:
            env.close()
    metrics: dict[str, Any] = {
        **pooled_metrics(recorded),
        "per_episode": [ep.metrics() for ep in recorded] if len(recorded) > 1 else None,
        "episodes": len(recorded),
        "env_id": env_id,
        "action_mode": kwargs.get("action_mode", "rate"),
    }
    return metrics, recorded


def evaluate(policy: Any, env_id: str, **options: Any) -> dict[str, Any]:
    """Score ``policy`` (see ``as_agent``) on ``env_id``: ``episodes`` episodes seeded ``seed``,
    ``seed + 1``, ..., or one episode per given reference, each to its end (or ``max_steps``); the
    keyword ``options`` are those of ``run_episodes`` (``seed``, ``episodes``, ``references``,
    ``max_steps``, ``env_kwargs``, ``on_step``), whose metrics this returns.

    Returns the pooled metrics under the leaderboard's names (``METRIC_KEYS``: ``mse``, ``rmse_mm``,
    ``max_error_mm``, ``ms_per_step``, ``ms_per_step_p99``, ``steps``, ``time_on_stop_s``,
    ``time_slack_s``, ``time_at_slip_s``), ``per_episode`` (each episode's own metrics, None for
    one episode), ``episodes``, ``env_id`` and ``action_mode``. ``env_kwargs`` (default: the mode the
    policy names, ``env_kwargs_of``) go to ``gym.make``. ``on_step(done, total)`` is called after
    every step."""
    return run_episodes(policy, env_id, **options)[0]


def run_task(
    policy: Any,
    task: str,
    *,
    suite: str | Suite = "quick",
    max_steps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    on_step: Callable[[int, int], None] | None = None,
) -> tuple[dict[str, Any], list[Episode]]:
    """``evaluate_task``, with the recorded episodes beside the metrics (what a leaderboard job runs)."""
    s = _suite(suite)
    heldout = is_heldout(task)
    metrics, recorded = run_episodes(
        policy,
        task_env_id(task),
        seed=EVAL_SEED,
        references=heldout_references(s.heldout_seeds, s.heldout_duration) if heldout else None,
        max_steps=s.max_steps if max_steps is None else max_steps,
        env_kwargs=env_kwargs,
        on_step=on_step,
    )
    metrics["per_reference"] = [ep.metrics() for ep in recorded] if heldout else None
    del metrics["per_episode"]
    metrics.update(task=task, suite=s.name)
    return metrics, recorded


def evaluate_task(policy: Any, task: str, **options: Any) -> dict[str, Any]:
    """Score ``policy`` on one leaderboard task (``TASKS``) as the board does: the paper tasks from
    seed ``EVAL_SEED``; ``heldout`` tasks on the suite's held-out references, reference i from seed
    ``EVAL_SEED + i``, pooled (``per_reference``: each one's metrics). The metrics of ``evaluate``
    plus ``per_reference``, ``task`` and ``suite``; the keyword ``options`` are those of ``run_task``
    (``suite``, ``max_steps``, ``env_kwargs``, ``on_step``)."""
    return run_task(policy, task, **options)[0]


def evaluate_suite(
    policy: Any,
    *,
    suite: str | Suite = "quick",
    tasks: list[str] | tuple[str, ...] | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, dict[str, Any]]:
    """A row of the board: ``evaluate_task`` on every task (default ``TASKS``: every world), by task.
    A policy that runs in one world only is scored on that world's tasks
    (``tasks=[t for t in TASKS if TASK_WORLDS[t][1] is None]``, the paper's)."""
    tasks = list(TASKS if tasks is None else tasks)
    bad = [t for t in tasks if t not in TASK_WORLDS]
    if bad:
        raise ValueError(f"unknown tasks {bad}; valid: {', '.join(TASKS)}")
    return {t: evaluate_task(policy, t, suite=suite, env_kwargs=env_kwargs) for t in tasks}


__all__ = [
    "EVAL_SEED",
    "METRIC_KEYS",
    "SUITES",
    "TASKS",
    "TASK_WORLDS",
    "Agent",
    "Episode",
    "Suite",
    "as_agent",
    "evaluate",
    "evaluate_suite",
    "evaluate_task",
    "heldout_references",
    "is_heldout",
    "pooled_metrics",
    "run_episode",
    "run_episodes",
    "run_task",
    "task_env_id",
]
