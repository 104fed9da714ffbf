"""NN-MPC controller time per step: the hand-condensed DAQP path against the cvxpy DPP path, side by side.

``python -m benchmarks.mpc_speed`` runs both agents in lockstep on two copies of the same task (each
step, first the fast agent acts on its env, then the cvxpy agent on its own), so both see the same
machine load; it also times the surrogate's Jacobian analytically and with torch autograd, and
solves the same recorded QPs with both paths to check the first move. It stores what it measured in
docs/mpc/speed.json and writes docs/mpc.md rendered from the data stored beside it
(``benchmarks.reports.mpc.page_text``: its table between the ``mpc_speed`` markers, after the report's
section; ``--render-only``: from the stored files, without measuring). ``--doc PAGE`` writes the page
PAGE and its data in mpc/ beside it instead, and nothing else.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks import stored
from benchmarks.pages import replace_text
from benchmarks.reports.mpc import SPEED, page_text, render_speed
from cdra_gym.tasks import PAPER_TASKS

DOC = Path(__file__).resolve().parents[1] / "docs" / "mpc.md"
DATA_NAME = SPEED
"""What the benchmark measured, stored in docs/mpc/ beside the page's other data."""


def data_dir(doc: Path) -> Path:
    """Where the data and figures of the page ``doc`` live: mpc/ beside it (docs/mpc/ for docs/mpc.md)."""
    return doc.parent / "mpc"


def add_page_arguments(ap: argparse.ArgumentParser, doc_help: str, render_help: str) -> None:
    """The options both scripts of the mpc page take, each with its own help: ``--doc`` (the page,
    default docs/mpc.md) and ``--render-only``."""
    ap.add_argument("--doc", type=Path, default=DOC, help=doc_help)
    ap.add_argument("--render-only", action="store_true", help=render_help)


def check_doc(ap: argparse.ArgumentParser, doc: Path) -> None:
    """Refuse (``ap.error``) a ``--doc`` that names a directory instead of the page."""
    if doc.is_dir():
        ap.error(f"--doc {doc} is a directory: name the page to write (e.g. {doc / 'mpc.md'})")


def _timeit(fn: Any, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn()
        out[i] = (time.perf_counter() - t0) * 1e3
    return out


def jacobian_timings(surrogate: Any, n: int = 2000) -> dict[str, float]:
    """Median ms of one Jacobian: analytic numpy, torch.autograd.functional.jacobian, torch.func.jacrev."""
    import torch

    torch.set_num_threads(1)
    u = np.array([0.6, 0.5, 0.7])
    f = surrogate.net.torch_function()
    ut = torch.tensor(u)
    jr = torch.func.jacrev(f)
    res = {
        "analytic (numpy)": float(np.median(_timeit(lambda: surrogate.jacobian(u), n))),
        "torch.autograd.functional.jacobian": float(
            np.median(_timeit(lambda: torch.autograd.functional.jacobian(f, torch.tensor(u)).numpy(), n))
        ),
        "torch.func.jacrev": float(np.median(_timeit(lambda: jr(ut).numpy(), n))),
    }
    diff = np.abs(surrogate.jacobian(u) - torch.autograd.functional.jacobian(f, ut).numpy()).max()
    res["max |analytic - torch|"] = float(diff)
    return res


def lockstep(task: str, steps: int, surrogate: Any) -> dict[str, Any]:
    """Both agents on two copies of the task, alternating step by step; per-step ms and QP checks."""
    import gymnasium as gym

    import cdra_gym  # noqa: F401
    from agents.nn_mpc import make_default
    from cdra_gym.paper import TASKS as PAPER_IDS

    agents = {"daqp": make_default(surrogate=surrogate), "cvxpy": make_default(surrogate=surrogate, backend="cvxpy")}
    envs = {k: gym.make(PAPER_IDS[task]) for k in agents}
    state = {}
    for k, env in envs.items():
        obs, info = env.reset(seed=0)
        agents[k].reset(env)
        state[k] = (obs, info)
    ms = {k: [] for k in agents}
    recorded = []
    for t in range(steps):
        for k, agent in agents.items():
            obs, info = state[k]
            t0 = time.perf_counter()
            a = agent.act(obs, info)
            ms[k].append((time.perf_counter() - t0) * 1e3)
            obs, _, _, trunc, info = envs[k].step(a)
            state[k] = (obs, info)
        if t % 25 == 0:
            recorded.append(agents["daqp"].last_step_data)
    # the same QPs through both paths
    fast, ref = agents["daqp"].qp, agents["cvxpy"].qp
    first_move = [float(np.abs(fast.solve(d).moves[0] - ref.solve(d).moves[0]).max()) for d in recorded]
    qp_fast = np.concatenate([_timeit(lambda d=d: fast.solve(d), 5) for d in recorded])
    qp_ref = np.concatenate([_timeit(lambda d=d: ref.solve(d), 5) for d in recorded])
    out = {
        k: {
            "median": float(np.median(v)),
            "p99": float(np.percentile(v, 99)),
            "max": float(np.max(v)),
            "failures": agents[k].stats()["solver_failures"],
        }
        for k, v in ms.items()
    }
    out["qp_only"] = {"daqp": float(np.median(qp_fast)), "cvxpy": float(np.median(qp_ref))}
    out["first_move_max_diff"] = float(max(first_move))
    out["n_checked"] = len(recorded)
    return out


def horizontal_lockstep(task: str, steps: int) -> dict[str, Any]:
    """The horizontal world's default nn-mpc (``DeadbandMPCAgent``) and its compensating baseline
    (ik-bc) in lockstep on two copies of the task: per-step ms of ``act``."""
    import warnings

    import gymnasium as gym

    import agents
    from cdra_gym.envs.presets import env_id

    names = ("nn-mpc", "ik-bc")
    envs = [gym.make(env_id(task.capitalize(), "Horizontal")) for _ in names]
    ags = [agents.make(n) for n in names]
    ms: dict[str, list[float]] = {n: [] for n in names}
    state = []
    for env, agent in zip(envs, ags, strict=True):
        obs, info = env.reset(seed=0)
        agent.reset(env)
        state.append([obs, info])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(steps):
            for name, env, agent, st in zip(names, envs, ags, state, strict=True):
                t0 = time.perf_counter()
                action = agent.act(*st)
                ms[name].append((time.perf_counter() - t0) * 1e3)
                obs, _, term, trunc, info = env.step(action)
                st[:] = [obs, info]
    return {
        n: {"median": float(np.median(v)), "p99": float(np.percentile(v, 99)), "max": float(np.max(v))}
        for n, v in ms.items()
    }


def measure(tasks: list[str], steps: int) -> dict[str, Any]:
    """Every figure of the section, with the machine it was measured on."""
    import torch

    torch.set_num_threads(1)
    from agents.surrogates import load_surrogate

    surrogate = load_surrogate(None, kind="static")
    machine = {"python": platform.python_version(), "cpus": os.cpu_count(), "load_1min": os.getloadavg()[0]}
    jac = jacobian_timings(surrogate)
    return {
        "steps": steps,
        "machine": machine,
        "jacobian": jac,
        "results": {t: lockstep(t, steps, surrogate) for t in tasks},
        "horizontal": {t: horizontal_lockstep(t, steps) for t in tasks},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.mpc_speed", description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=1000, help="steps per task (each agent), >= 1")
    ap.add_argument("--tasks", nargs="+", default=list(PAPER_TASKS), choices=list(PAPER_TASKS))
    add_page_arguments(
        ap,
        doc_help=f"Markdown page to write (default docs/mpc.md); the data go to mpc/{DATA_NAME} beside it",
        render_help=f"rewrite the page from mpc/{DATA_NAME} (and the report's data) without measuring",
    )
    args = ap.parse_args(argv)
    path = data_dir(args.doc) / DATA_NAME
    if args.steps < 1:
        ap.error(f"--steps must be >= 1, got {args.steps}")
    check_doc(ap, args.doc)
    if args.render_only and not path.is_file():
        ap.error(f"--render-only: no {path} beside --doc {args.doc} to render from")
    data = stored.load_or_measure(path, lambda: measure(args.tasks, args.steps), args.render_only)
    replace_text(args.doc, page_text(data_dir(args.doc)))
    print(render_speed(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
