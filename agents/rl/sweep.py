"""Train and evaluate variants of the RL setup side by side: the record behind the choices that the
RL track's recipes (``hyperparams/``) rest on, measured before the track was one MDP.

    python -m agents.rl.sweep --out runs/sweep --docs docs/rl_tuning.md

Each variant in ``sweep.yaml`` (the default ``--variants``) is a set of overrides of one env
section of its base file (``sweep_base.yaml``, the earlier nested recipe format): ``env_kwargs``, ``transform`` and the algorithm's keywords. For
every variant the sweep writes ``OUT/<name>/hyperparams.yaml`` (the resolved file), trains with
``agents.rl.train`` into ``OUT/<name>/`` (resumable: a finished run is kept, an interrupted one
continues from its checkpoint), evaluates the deterministic policy on the two paper tasks (env seed
0) and writes ``OUT/<name>/result.json`` at once. A run directory whose config.json does not match
the variant is refused rather than reused. Then the finished variants are stored in the page's
record, ``DOCS/sweep.json`` beside ``--docs`` (the page's folder: results, the command that
measured them, the machine, and ``notes``: the reading of these results, written into the record
by hand and kept when the sweep rewrites it), the learning curves are drawn from the runs beside it,
and the page is rendered from the record. ``--render-only --docs PAGE`` renders the page from its
record alone, without runs.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.rl.common import ALGOS, TrainConfig, load_config
from cdra_gym.paper import TASKS

SWEEP = Path(__file__).with_name("sweep.yaml")
SWEEP_BASE = Path(__file__).with_name("sweep_base.yaml")
"""The recipes (earlier nested format) that the sweeps' variants override."""
_SECTIONS = ("env_kwargs", "transform")


def load_sweep(path: Path | str = SWEEP) -> dict[str, Any]:
    """The sweep file: ``defaults`` (algo, env_id, timesteps, seed) and ``variants`` by name."""
    with open(path) as f:
        data = yaml.safe_load(f)
    if not isinstance(data, dict) or not isinstance(data.get("variants"), dict) or not data["variants"]:
        raise ValueError(f"{path}: expected a mapping with a non-empty 'variants' mapping")
    defaults = {"algo": "td3", "env_id": "CDRA-Track-v0", "timesteps": 100_000, "seed": 0, **data.get("defaults", {})}
    # the hyperparameter file the variants override (the earlier nested format), relative to the
    # sweep file (default: sweep_base.yaml, the recipes of the time the sweeps ran)
    defaults["base"] = str(Path(path).parent / defaults["base"]) if defaults.get("base") else str(SWEEP_BASE)
    variants = {}
    for name, v in data["variants"].items():
        v = {**defaults, **(v or {})}
        unknown = sorted(set(v) - {*defaults, "description", "hyperparams", *_SECTIONS})
        if unknown:
            raise ValueError(f"{path}: variant {name!r} has unknown keys {unknown}")
        if v["algo"] not in ALGOS:
            raise ValueError(f"{path}: variant {name!r}: algo must be one of {ALGOS}, got {v['algo']!r}")
        variants[str(name)] = v
    return variants


def variant_hyperparams(variant: dict[str, Any], base: Path | str | None = None) -> dict[str, Any]:
    """The hyperparameter file's contents (``base``, default the variant's own base file) with the
    variant's overrides applied to its env section."""
    base = base or variant.get("base") or SWEEP_BASE
    with open(base) as f:
        data = {k: v for k, v in yaml.safe_load(f).items() if not str(k).startswith("_")}
    env_id, algo = variant["env_id"], variant["algo"]
    if env_id not in data:
        raise ValueError(f"{base}: no section for {env_id!r}")
    section = copy.deepcopy(data[env_id])
    for key in _SECTIONS:
        section[key] = {**(section.get(key) or {}), **(variant.get(key) or {})}
    section[algo] = {**section[algo], **(variant.get("hyperparams") or {})}
    data[env_id] = section
    return data


def evaluate(run_dir: Path, algo: str) -> dict[str, Any]:
    """Paper-task metrics of the run's deterministic policy (env seed 0), plus the mean absolute
    change of the action from step to step (how much the commands chatter)."""
    import gymnasium as gym

    import agents
    import cdra_gym  # noqa: F401  (registers the envs)
    from cdra_gym.evaluation import run_episode

    agent = agents.make(algo, path=run_dir)
    out = {}
    for task, env_id in TASKS.items():
        env = gym.make(env_id, **agent.action_kwargs)
        ep = run_episode(env, agent, seed=0)
        env.close()
        m = ep.metrics()
        m["action_change"] = float(np.mean(np.abs(np.diff(ep.actions, axis=0))))
        out[task] = m
    return out


def run_variant(name: str, variant: dict[str, Any], out: Path, progress_bar: bool = False) -> dict[str, Any]:
    """Train (or resume) and evaluate one variant; returns and writes OUT/<name>/result.json."""
    from agents.rl.train import train

    run_dir = out / name
    result_path = run_dir / "result.json"
    run_dir.mkdir(parents=True, exist_ok=True)
    hp_path = run_dir / "hyperparams.yaml"
    hp_path.write_text(yaml.safe_dump(variant_hyperparams(variant)))
    want = load_config(variant["algo"], variant["env_id"], hp_path).to_dict()
    meta_path = run_dir / "config.json"
    if meta_path.exists():
        have = json.loads(meta_path.read_text())["config"]
        if TrainConfig.from_dict(have).to_dict() != want:
            raise ValueError(f"{run_dir} holds a run of another configuration; remove it or rename the variant")
    if result_path.exists():
        result = json.loads(result_path.read_text())
        if result.get("timesteps") == variant["timesteps"] and result.get("seed") == variant["seed"]:
            return result
    meta = train(
        variant["algo"],
        variant["env_id"],
        int(variant["timesteps"]),
        int(variant["seed"]),
        run_dir,
        resume=True,
        progress_bar=progress_bar,
        checkpoint_freq=max(int(variant["timesteps"]) // 4, 1000),
        hyperparams=hp_path,
    )
    result = {
        "name": name,
        "description": variant.get("description", ""),
        "algo": variant["algo"],
        "env_id": variant["env_id"],
        "timesteps": int(variant["timesteps"]),
        "seed": int(variant["seed"]),
        "train_wall_time_s": float(meta["wall_time_s"]),
        "tasks": evaluate(run_dir, variant["algo"]),
    }
    tmp = result_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=2))
    tmp.replace(result_path)
    return result


def write_docs(results: list[dict[str, Any]], out: Path, docs: Path, command: str) -> None:
    """Store the finished variants in the page's record (keeping its notes), draw their learning
    curves from the runs in ``out`` and render the page."""
    fig_dir = docs.with_suffix("")
    fig_dir.mkdir(parents=True, exist_ok=True)
    from benchmarks.reports.rl_tuning import record_path, render  # the page's renderer, in the reports wing

    path = record_path(docs)
    old = json.loads(path.read_text()) if path.is_file() else {}
    record = {
        "command": command,
        "machine": f"a {os.cpu_count()}-core {platform.machine()} machine",
        "notes": old.get("notes", ""),
        "results": results,
    }
    path.write_text(json.dumps(record, indent=1) + "\n")
    _plot_curves(results, out, fig_dir / "learning_curves.png")
    docs.write_text(render(record, docs))


def _plot_curves(results: list[dict[str, Any]], out: Path, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.rl.train import read_learning_curve

    fig, ax = plt.subplots(figsize=(9, 5))
    colours = plt.get_cmap("tab20").colors
    for i, r in enumerate(results):
        curve = out / r["name"] / "learning_curve.csv"
        if not curve.exists():
            continue
        columns = read_learning_curve(curve)
        steps, err = columns["timesteps"], columns["mean_error_mm"]
        if not steps.size:
            continue
        k = min(10, len(err))
        smooth = np.convolve(err, np.ones(k) / k, mode="valid")
        ax.plot(steps[k - 1 :], smooth, label=r["name"], lw=1.2, color=colours[i % len(colours)])
    ax.set(
        xlabel="training env steps",
        ylabel="mean tracking error per episode (mm, 10-episode mean)",
        xscale="log",
        yscale="log",
    )
    ax.set_title("Learning curves of the sweep variants (training references, with exploration)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m agents.rl.sweep",
        description="Train and evaluate the variants of the RL setup listed in a sweep file, one after "
        "another, and write their table. Resumable: finished variants are kept, interrupted ones continue.",
    )
    ap.add_argument("--variants", type=Path, default=SWEEP, help="the sweep YAML (default: the shipped sweep.yaml)")
    ap.add_argument(
        "--out",
        type=Path,
        default=Path("runs/sweep"),
        help="directory of the runs, one folder per variant (default runs/sweep)",
    )
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these variants (default: all)")
    ap.add_argument("--docs", type=Path, default=None, help="write the markdown table here (e.g. docs/rl_tuning.md)")
    ap.add_argument(
        "--render-only",
        action="store_true",
        help="render --docs from its stored record (DOCS/sweep.json beside it) without running anything",
    )
    ap.add_argument("--list", action="store_true", help="print the variants and exit")
    ap.add_argument("--progress", action="store_true", help="show SB3's progress bar for each training run")
    args = ap.parse_args(argv)

    if args.render_only:
        if args.docs is None:
            ap.error("--render-only needs --docs PAGE")
        try:
            from benchmarks.reports.rl_tuning import load_record, render

            args.docs.write_text(render(load_record(args.docs), args.docs))
        except FileNotFoundError as exc:
            ap.error(str(exc))
        print(f"wrote {args.docs}")
        return 0
    variants = load_sweep(args.variants)
    if args.list:
        for name, v in variants.items():
            print(f"{name}: {v['algo']} {v['timesteps']:,} steps on {v['env_id']}: {v.get('description', '')}")
        return 0
    names = args.only or list(variants)
    unknown = [n for n in names if n not in variants]
    if unknown:
        ap.error(f"unknown variants {unknown}; the sweep has {', '.join(variants)}")

    from tqdm import tqdm

    results = []
    bar = tqdm(names, desc="variants", unit="variant")
    for name in bar:
        bar.set_postfix_str(name)
        r = run_variant(name, variants[name], args.out, progress_bar=args.progress)
        t = r["tasks"]
        tqdm.write(f"{name}: rhombus MSE {t['rhombus']['mse']:.2e}, circle MSE {t['circle']['mse']:.2e}")
        results.append(r)
    if args.docs:
        done = [json.loads(p.read_text()) for p in sorted(args.out.glob("*/result.json"))]
        done = [r for r in done if r["name"] in variants]
        for r in done:  # the sweep file's description, which may have been made clearer since the run
            r["description"] = variants[r["name"]].get("description", r["description"])
        command = "python -m agents.rl.sweep " + " ".join(sys.argv[1:] if argv is None else argv)
        write_docs(done, args.out, args.docs, command)
        print(f"wrote {args.docs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
