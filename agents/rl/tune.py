"""Tune an RL track recipe with rl-baselines3-zoo's own optuna search, on training references only.

    python -m agents.rl.tune --algo sac --env CDRA-Track-v0 --trials 12 --timesteps 20000 --out runs/tune

runs ``python -m rl_zoo3.train ... -optimize`` on the recipe of ``agents/rl/hyperparams/ALGO.yml``:
rl-zoo's samplers (TPE) and median pruner, each trial trained for ``--timesteps`` env steps and
scored by rl-zoo on the same env id, unseeded, so on fresh references of the training
distribution, never on the paper tasks or the leaderboard's held-out references (fixed seeds
1001-1010 of CDRA-Track-v0). The study lives in ``OUT/<algo>-<env>.log`` (optuna's journal file),
so an interrupted search continues where it stopped when run again (``--trials`` counts every trial of
the study, earlier runs' too; a trial cut off by an interruption stays RUNNING in the journal and
counts). Ctrl-C ends the search after rl-zoo's own handling and still stores what it found.

When the search ends, its trials are stored as ``DOCS_DIR/<algo>-<env>.json`` (``--docs``, default
``docs/rl_track_tuning.md``; the JSON goes to the folder named like the page) and the page is
rendered from every stored study; ``--render-only`` re-renders it from them. ``--write-recipe``
also writes the best trial's hyperparameters into the recipe file, in its ``_ALGO`` block (shared
by every env id of that file).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from agents.rl.common import ALGOS, load_config, recipe_file
from cdra_gym.provenance import git_revision

REPO = Path(__file__).resolve().parents[2]
DOCS_PAGE = REPO / "docs" / "rl_track_tuning.md"


def study_name(algo: str, env_id: str) -> str:
    return f"{algo}-{env_id}"


def zoo_command(algo: str, env_id: str, trials: int, timesteps: int, out: Path, conf: Path, jobs: int = 1) -> list[str]:
    """The rl-zoo command line of one search (written into the study record)."""
    return [
        sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", env_id, "--gym-packages", "cdra_gym",
        "-conf", str(conf), "-optimize", "--n-trials", str(trials), "--max-total-trials", str(trials), "--n-jobs", str(jobs),
        "-n", str(timesteps),
        "--sampler", "tpe", "--pruner", "median", "--n-evaluations", "2", "--eval-episodes", "4",
        "--n-startup-trials", str(min(5, trials)), "--storage", str(out / f"{study_name(algo, env_id)}.log"),
        "--study-name", study_name(algo, env_id), "--log-folder", str(out / "logs"), "--no-optim-plots",
        "--eval-freq", "-1",
    ]  # fmt: skip


def export_study(algo: str, env_id: str, out: Path, meta: dict[str, Any]) -> dict[str, Any]:
    """The study's trials (number, state, value, params, duration, the hyperparameters rl-zoo made of
    them) as a JSON-able record."""
    import optuna
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER

    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(out / f"{study_name(algo, env_id)}.log"))
    )
    study = optuna.load_study(study_name=study_name(algo, env_id), storage=storage)
    trials = []
    for t in study.trials:
        duration = (t.datetime_complete - t.datetime_start).total_seconds() if t.datetime_complete else None
        trials.append(
            {
                "number": t.number,
                "state": t.state.name,
                "value": t.value,
                "params": t.params,
                "duration_s": duration,
                "hyperparams": _yamlable(HYPERPARAMS_CONVERTER[algo](dict(t.params))) if t.params else {},
            }
        )
    return {**meta, "algo": algo, "env_id": env_id, "trials": trials}


def _yamlable(hp: dict[str, Any]) -> dict[str, Any]:
    """rl-zoo's converted hyperparameters with the activation class as its rl-zoo name (``nn.ReLU``)."""
    return json.loads(json.dumps(hp, default=lambda x: f"nn.{x.__name__}"))


def best_trial(record: dict[str, Any]) -> dict[str, Any] | None:
    """The complete trial with the highest value (rl-zoo maximises the mean evaluation return)."""
    done = [t for t in record["trials"] if t["state"] == "COMPLETE" and t["value"] is not None]
    return max(done, key=lambda t: t["value"]) if done else None


def policy_kwargs_text(pk: dict[str, Any]) -> str:
    """``policy_kwargs`` as rl-zoo's string form, ``dict(net_arch=[64, 64], activation_fn=nn.ReLU)``."""
    parts = [f"{k}={v}" if isinstance(v, str) and v.startswith("nn.") else f"{k}={v!r}" for k, v in pk.items()]
    return "dict(" + ", ".join(parts) + ")"


def write_recipe(algo: str, hyperparams: dict[str, Any], path: Path | None = None) -> Path:
    """Replace the keys of ``hyperparams`` in the ``_ALGO: &ALGO`` block of the recipe file (the
    hyperparameters every env id of the file shares), keeping the rest of the file as it is."""
    path = path or recipe_file(algo)
    lines = path.read_text().splitlines()
    head = lines.index(f"_{algo}: &{algo}")
    end = next((i for i in range(head + 1, len(lines)) if not lines[i].startswith(" ")), len(lines))
    block = _block_items(lines[head + 1 : end])
    for key, value in hyperparams.items():
        block[key] = policy_kwargs_text(value) if key == "policy_kwargs" else value
    new = [f"  {k}: {json.dumps(v) if isinstance(v, str) else _scalar(v)}" for k, v in block.items()]
    path.write_text("\n".join([*lines[: head + 1], *new, *lines[end:]]) + "\n")
    return path


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_scalar(x)}" for k, x in v.items()) + "}"
    return json.dumps(v)


def _block_items(lines: list[str]) -> dict[str, Any]:
    """The top-level keys of a recipe block (two-space indented YAML), nested values as parsed."""
    import yaml

    return dict(yaml.safe_load("\n".join(line[2:] for line in lines)) or {})


def _page_dir(page: Path) -> Path:
    return page.with_suffix("").parent / page.stem


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m agents.rl.tune",
        description="Tune an RL track recipe with rl-zoo's optuna search on training references only, store the "
        "study beside the page and render the page.",
    )
    ap.add_argument("--algo", choices=ALGOS, help="the algorithm whose recipe to tune (not with --render-only)")
    ap.add_argument("--env", default="CDRA-Track-v0", help="the env id to tune on (default CDRA-Track-v0)")
    ap.add_argument(
        "--trials", type=int, default=12, help="trials in the study in all, counting earlier runs' (default 12)"
    )
    ap.add_argument("--timesteps", type=int, default=20_000, help="env steps each trial trains for (default 20000)")
    ap.add_argument("--out", type=Path, default=Path("runs/tune"), help="the study's journal and rl-zoo's logs")
    ap.add_argument(
        "--docs",
        type=Path,
        default=DOCS_PAGE,
        help="the page to write; its study JSON goes to the folder named like it",
    )
    ap.add_argument("--conf", type=Path, help="the recipe file to tune (default agents/rl/hyperparams/ALGO.yml)")
    ap.add_argument(
        "--write-recipe", action="store_true", help="write the best trial's hyperparameters into the recipe file"
    )
    ap.add_argument(
        "--render-only", action="store_true", help="re-render the page from the stored studies; run nothing"
    )
    args = ap.parse_args(argv)
    from benchmarks.pages import page_path_problem, replace_text

    problem = page_path_problem(args.docs)
    if problem:
        ap.error(f"--docs: {problem}")
    store = _page_dir(args.docs)
    if not args.render_only:
        if args.algo is None:
            ap.error("--algo is required unless --render-only")
        if args.trials < 1 or args.timesteps < 1:
            ap.error("--trials and --timesteps must be >= 1")
        conf = args.conf or recipe_file(args.algo)
        args.out.mkdir(parents=True, exist_ok=True)
        cmd = zoo_command(args.algo, args.env, args.trials, args.timesteps, args.out, conf)
        proc = subprocess.Popen(cmd)
        try:
            returncode = proc.wait()
        except KeyboardInterrupt:  # the same Ctrl-C ends rl-zoo's search, which then reports: store it
            returncode = proc.wait()
        if returncode != 0:
            print(f"rl-zoo's search exited {returncode}; nothing stored", file=sys.stderr)
            return 1
        import optuna
        import rl_zoo3

        meta = {
            "command": " ".join(["python", *cmd[1:]]).replace(f"{REPO}/", ""),
            "timesteps": args.timesteps,
            "rl_zoo3": rl_zoo3.__version__,
            "optuna": optuna.__version__,
            "git_revision": git_revision(REPO),
            "written": bool(args.write_recipe),
            "env_kwargs": load_config(args.algo, args.env, conf).env_kwargs,
        }
        record = export_study(args.algo, args.env, args.out, meta)
        store.mkdir(parents=True, exist_ok=True)
        replace_text(store / f"{study_name(args.algo, args.env)}.json", json.dumps(record, indent=1))
        best = best_trial(record)
        if args.write_recipe and best is not None:
            print(
                f"wrote trial {best['number']}'s hyperparameters into {write_recipe(args.algo, best['hyperparams'], conf)}"
            )
    from benchmarks.reports.rl_tuning import render_studies  # the page's renderer, in the reports wing

    replace_text(args.docs, render_studies(store))
    print(args.docs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
