"""The leaderboard's plan: its budgets, its agents and tasks, and the jobs a run is made of.

``plan`` turns a budget, the agents, the tasks and the seeds into a training job per RL policy to
learn and an evaluation job per (agent, seed, task). A job is a plain dict (``TrainJob``,
``EvalJob``: typed for the reader, plain at run time), picklable for a process pool or a Ray task
(``benchmarks.jobs.run_job`` runs it), stored as JSON in each result, hashed into its model dir's
name (``benchmarks.jobs.spec_hash``) and compared by ``--resume`` (``benchmarks.jobs.spec_diff``).
``benchmarks.leaderboard_runner`` runs the plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypedDict

from agents.rl.common import ALGOS, LEARNERS, RESIDUAL_LEARNERS, RESIDUAL_WRAPPER, learner_algo, load_config
from benchmarks.jobs import (
    RAND_TRAIN_ENV,
    TRAIN_ENV,
    VARIANTS,
    job_id,
    outside_kind,
    sb3_class,
    spec_hash,
    world_train_env,
)
from cdra_gym.evaluation import SUITES, TASK_WORLDS, is_heldout
from cdra_gym.paper import TASKS as PAPER_TASKS

TASKS = tuple(TASK_WORLDS)
"""The paper's rhombus, circle and held-out references, in the paper's world and in every harder
world of cdra_gym.envs.presets (``rhombus-horizontal``...)."""
CLASSICAL = ("hold", "ik-pi", "ik-bc", "nn-mpc", "nn-mpc-paper", "nn-mpc-adaptive", "ik-bc-adaptive", "ik-bc-accel")
DEFAULT_AGENTS = (*CLASSICAL, *ALGOS, *RESIDUAL_LEARNERS)
"""The board's agents: the reference controllers, the RL track's algorithms and its residual
learner (``residual-sac``: SAC's correction on top of ik-bc, ``agents.rl.residual``), every one of
them trained in the same MDP (``agents/rl/hyperparams/``). The shipped checkpoints (``sac:shipped``...)
were trained in other MDPs, each its own: ``--agents`` still runs them, the default board does not."""


@dataclass(frozen=True)
class Budget:
    """How much compute a leaderboard run spends."""

    name: str
    seeds: int
    """Training seeds of each RL agent (the non-learning agents are deterministic: one run)."""
    train_steps: dict[str, int]
    """Env steps of RL training per run, by algorithm (a residual learner trains its algorithm's)."""
    heldout_seeds: tuple[int, ...]
    """Seeds of the held-out CDRA-Track-v0 references (never the training draws)."""
    heldout_duration: float
    """Length of each held-out reference, in s."""
    agents: tuple[str, ...] = DEFAULT_AGENTS
    max_steps: int | None = None
    """Cap on evaluation episode length in steps (only the test budget uses it: truncated tasks)."""
    train_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    """SB3 keyword overrides by algorithm (tiny runs only; a residual learner takes its algorithm's)."""
    cost: str = ""
    """The cost in words, an estimate (a run's measured wall time is in its own page, from its meta)."""


def _budget(name: str, suite: str, **settings: Any) -> Budget:
    """The budget ``name``, evaluated on the held-out references (and the episode cap) of the suite ``SUITES[suite]``."""
    s = SUITES[suite]
    return Budget(
        name, heldout_seeds=s.heldout_seeds, heldout_duration=s.heldout_duration, max_steps=s.max_steps, **settings
    )


BUDGETS: dict[str, Budget] = {
    b.name: b
    for b in (
        _budget(
            "smoke",
            "smoke",
            seeds=1,
            train_steps={"ppo": 2048, "sac": 2500, "td3": 2500},
            cost="a few minutes on 2 workers (every agent on every task in every world, tiny trainings: it proves "
            "the pipeline, not the policies)",
        ),
        _budget(
            "quick",
            "quick",
            seeds=5,
            train_steps={"ppo": 200_000, "sac": 400_000, "td3": 400_000},
            agents=(*CLASSICAL, *ALGOS, *RESIDUAL_LEARNERS, "sac:rand"),
            cost="43 min on 2 workers, measured (the board of 2026-12-25 14:13 UTC, git 1aa7989: 25 trainings and 396 "
            "evaluations, 38 min of training and 6 of evaluation): 5 seeds x 3 algorithms and the residual learner on "
            "CDRA-Track-v0 (SAC and the residual at 8 gradient steps per step there, 255 / 305 s a training against "
            "150 / 190 s at 4) and SAC on the randomised plant (ppo:rand, td3:rand, residual-sac:rand and the :world "
            "variants from standard on)",
        ),
        _budget(
            "standard",
            "full",
            seeds=5,
            train_steps={"ppo": 1_000_000, "sac": 1_000_000, "td3": 1_000_000},
            agents=(*DEFAULT_AGENTS, *(f"{a}:{v}" for v in ("rand", "world") for a in LEARNERS)),
            cost="about 5 h on 2 workers, an estimate (the quick board's training times scaled by steps: 4 h of "
            "training, 80 of them, and about 50 min of evaluation on 10 held-out references of 20 s): 5 seeds x 3 "
            "algorithms and the residual learner, each on CDRA-Track-v0, on the randomised plant and on each harder "
            "world's own references, 1M env steps each, the scale rl-zoo uses for continuous control (2.5x the quick "
            "budget's for SAC and TD3, 5x for PPO)",
        ),
        _budget(
            "full",
            "full",
            seeds=10,
            train_steps={"ppo": 2_000_000, "sac": 4_000_000, "td3": 4_000_000},
            agents=(*DEFAULT_AGENTS, *(f"{a}:{v}" for v in ("task", "rand", "world") for a in LEARNERS)),
            cost="600M env steps of training for ppo, sac and td3, and the residual learner's as sac's (10 seeds x 6 "
            "trainings per algorithm: budget, task on each paper task, rand, world on Horizontal and on SoftCable): "
            "process-hours, meant for --backend ray on a cluster; not yet run",
        ),
        # Hidden from --help: the tests' budget (truncated episodes, a few hundred training steps).
        _budget(
            "tiny",
            "tiny",
            seeds=1,
            train_steps={"ppo": 128, "sac": 256, "td3": 256},  # sac, td3: 4 steps of their 64 envs
            train_overrides={
                "ppo": {"n_steps": 32, "batch_size": 64, "n_epochs": 1},
                "sac": {"learning_starts": 100, "batch_size": 32},
                "td3": {"learning_starts": 100, "batch_size": 32},
            },
            cost="seconds (tests only)",
        ),
    )
}


# ---------------------------------------------------------------------------- jobs
class _TrainJobSpec(TypedDict):
    kind: Literal["train"]
    algo: str
    """One of ``agents.rl.common.LEARNERS`` (an SB3 algorithm, or a residual learner)."""
    env_id: str
    """The registered env it trains on."""
    seed: int
    steps: int
    """Env steps of training (the budget's, by algorithm)."""
    overrides: dict[str, Any]
    """SB3 keyword overrides (the budget's, by algorithm; tiny runs only)."""
    config: dict[str, Any]
    """The resolved training config (``agents.rl.common.TrainConfig.to_dict``)."""
    dir: str
    """The model dir it trains into, named with the hash of the rest of the spec."""


class TrainJob(_TrainJobSpec, total=False):
    """A job training one RL policy (``train_job``): every key but ``progress`` is set."""

    progress: str
    """Where the job reports its progress (set by the runner when it hands the job over; not spec)."""


class _EvalJobSpec(TypedDict):
    kind: Literal["eval"]
    agent: str
    """The agent spec as given (``sac``, ``sac:rand``, ``hold``, ``my_pkg.agent:make``...)."""
    task: str
    """One of ``TASKS``."""
    seed: int
    """The training seed of the policy (0 for the non-learning agents)."""


class EvalJob(_EvalJobSpec, total=False):
    """A job evaluating one agent on one task (``plan``). ``plan`` sets the keys below in this order
    (the order of the stored JSON), each where it applies: ``max_steps`` always (None: whole episodes)."""

    model_dir: str
    """A trained agent's model dir (its ``TrainJob``'s ``dir``)."""
    needs: str
    """The id (``benchmarks.jobs.job_id``) of the training it needs."""
    heldout_seeds: list[int]
    """The held-out tasks' reference seeds (the budget's)."""
    heldout_duration: float
    """The held-out tasks' reference length, in s (the budget's)."""
    max_steps: int | None
    """The cap on the episode length in steps (the budget's)."""
    progress: str
    """Where the job reports its progress (set by the runner when it hands the job over; not spec)."""


Job = TrainJob | EvalJob
"""A leaderboard job, as ``benchmarks.jobs.run_job`` takes it."""


# ---------------------------------------------------------------------------- planning
def parse_agent(spec: str) -> tuple[str, str]:
    """(name, variant) of an agent spec NAME or NAME:VARIANT; an outside agent (``module:factory``
    or an SB3 model ``.zip``, see ``benchmarks.jobs.outside_kind``) is (spec, "outside") once its
    module imports and its factory exists (or its model file exists). ValueError naming the valid ones."""
    import agents

    kind = outside_kind(spec)
    if kind is not None:
        _check_outside(spec, kind)
        return spec, "outside"
    name, _, variant = spec.partition(":")
    if name not in agents.REGISTRY:
        raise ValueError(f"unknown agent {name!r}; valid agents: {', '.join(agents.names())}")
    if variant and (name not in LEARNERS or variant not in VARIANTS):
        raise ValueError(
            f"bad agent spec {spec!r}: only {', '.join(LEARNERS)} take a variant, one of {', '.join(VARIANTS)}"
        )
    if name in RESIDUAL_LEARNERS and variant == "shipped":
        raise ValueError(f"bad agent spec {spec!r}: {name} has no shipped checkpoint")
    return name, variant or ("budget" if name in LEARNERS else "")


def _check_outside(spec: str, kind: str) -> None:
    """ValueError when an outside agent cannot be reached (before any job runs)."""
    import importlib

    if kind == "sb3":
        if not Path(spec).is_file():
            raise ValueError(f"--agents {spec}: no such model file")
        sb3_class(Path(spec))
        return
    if kind == "zoo":
        from agents.rl.policy import zoo_config

        zoo_config(spec)  # ValueError for a run the project cannot evaluate as trained
        return
    module, _, attr = spec.partition(":")
    try:
        found = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"--agents {spec}: cannot import {module!r} ({exc}); is it on PYTHONPATH?") from exc
    if not callable(getattr(found, attr, None)):
        raise ValueError(f"--agents {spec}: {module} has no callable {attr!r}")


def plan(
    budget: Budget, out: Path, agents: list[str], tasks: list[str], seeds: int
) -> tuple[list[TrainJob], list[EvalJob]]:
    """(train jobs, eval jobs) for the run; eval jobs of trained agents name their model dir."""
    train: dict[str, TrainJob] = {}
    evals: list[EvalJob] = []
    for spec in agents:
        name, variant = parse_agent(spec)
        learning = name in LEARNERS and variant != "shipped"
        for seed in range(seeds) if learning else [0]:
            for task in tasks:
                if variant == "task" and task not in PAPER_TASKS:
                    continue  # trained on a paper task: evaluated there only
                job: EvalJob = {"kind": "eval", "agent": spec, "task": task, "seed": seed}
                if learning:
                    by_variant = {"task": PAPER_TASKS.get(task), "rand": RAND_TRAIN_ENV, "world": world_train_env(task)}
                    env_id = by_variant.get(variant, TRAIN_ENV)
                    tj = train_job(budget, name, env_id, seed, out)
                    train[job_id(tj)] = tj
                    job["model_dir"] = tj["dir"]
                    job["needs"] = job_id(tj)
                if is_heldout(task):
                    job["heldout_seeds"] = list(budget.heldout_seeds)
                    job["heldout_duration"] = budget.heldout_duration
                job["max_steps"] = budget.max_steps
                evals.append(job)
    return list(train.values()), evals


def train_job(budget: Budget, algo: str, env_id: str, seed: int, out: Path) -> TrainJob:
    """The job training ``algo`` (one of ``LEARNERS``) on ``env_id``: its whole spec (steps,
    overrides and the resolved training config of its recipe, agents/rl/hyperparams/ALGO.yml) and a
    model dir named with the spec's hash, so that a run of another spec never trains into, or
    reuses, this one's model. A residual learner trains as long as its algorithm does."""
    overrides = budget.train_overrides.get(learner_algo(algo), {})
    job = TrainJob(
        kind="train",
        algo=algo,
        env_id=env_id,
        seed=seed,
        steps=budget.train_steps[learner_algo(algo)],
        overrides=overrides,
        config=load_config(algo, env_id, overrides=overrides or None).to_dict(),
        dir="",  # spec_hash leaves the model paths out
    )
    job["dir"] = str(out / "models" / f"{algo}-{env_id}-s{seed}-{spec_hash(job)}")
    return job


def rl_track(train_jobs: list[TrainJob]) -> dict[str, dict[str, Any]]:
    """Per training env id: the MDP its RL agents learn (env arguments and wrappers), the same for
    every algorithm (ValueError when two algorithms' recipes disagree on it). A residual learner's
    MDP is the same one with the base controller acting under the policy (its residual wrapper,
    left out here): the rest must agree too."""
    track: dict[str, dict[str, Any]] = {}
    for j in train_jobs:
        cfg = j["config"]
        mdp = {
            "env_kwargs": cfg["env_kwargs"],
            "wrappers": [w for w in cfg.get("wrappers") or [] if w[0] != RESIDUAL_WRAPPER],
            "transform": cfg.get("transform"),
        }
        if track.setdefault(j["env_id"], mdp) != mdp:
            raise ValueError(
                f"the recipes disagree on the MDP of {j['env_id']}: {track[j['env_id']]} against {mdp} ({j['algo']})"
            )
    return track


def budget_scope(budget: Budget) -> dict[str, Any]:
    """The settings a budget fixes for every job, as a run's meta records them."""
    return {
        "heldout_seeds": list(budget.heldout_seeds),
        "heldout_duration": budget.heldout_duration,
        "max_steps": budget.max_steps,
        "train_steps": budget.train_steps,
    }
