"""``python -m agents.sysid --out DIR``: chirp data, the paper's three static experiments, LM against
Adam, the dynamic surrogate and the open-loop replays; writes DIR/metrics.json, DIR/report.md,
DIR/figures/*.png, DIR/dataset.npz and DIR/models/{static,dynamic}.{pt,json}."""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
from types import ModuleType

from agents.sysid import data as sysid_data
from agents.sysid import pipeline
from agents.sysid.flags import Flag, add_config_flags, config_flags, config_from_flags
from agents.sysid.metrics import DEFAULT_HORIZON
from cdra_gym import jsonio
from cdra_gym.physics import ArmParams

DATA_FLAGS: list[Flag] = config_flags(sysid_data.ChirpConfig)
"""The flags of ``ChirpConfig``'s fields (``agents.sysid.flags``): a new field is a new flag."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="python -m agents.sysid",
        description=__doc__,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument("--out", type=Path, default=None, help="output directory (created); required unless --render-only")
    ap.add_argument("--seed", type=int, default=0, help="seed of the data, the splits and the weights")
    g = ap.add_argument_group("data (chirp excitation)")
    add_config_flags(g, sysid_data.ChirpConfig)
    g.add_argument(
        "--heldout", type=int, default=2, help="records held out of all fitting (dynamic test, static check)"
    )
    g.add_argument(
        "--params",
        type=str,
        default=None,
        help="the world: ArmParams overrides as a JSON object, e.g. '{\"gravity\": 0}' (default: the paper's)",
    )
    g.add_argument(
        "--world",
        type=str,
        default=None,
        help="name of the world in file names and the page: models <kind>-WORLD.pt, DOCS/sysid/WORLD/ "
        "(default: 'paper' for the paper's ArmParams, which keeps the plain names, else 'custom')",
    )
    g = ap.add_argument_group("static nets (Levenberg-Marquardt)")
    g.add_argument(
        "--max-epochs",
        type=int,
        default=400,
        help="LM epoch limit (trainlm's default is 1000; lowered to keep the whole run near 2 minutes)",
    )
    g.add_argument("--adam-epochs", type=int, default=3000, help="Adam epoch limit in the LM-vs-Adam comparison")
    g.add_argument("--adam-time", type=float, default=10.0, help="Adam time limit, s")
    g = ap.add_argument_group("dynamic net")
    g.add_argument("--na", type=int, default=2, help="output (residual) history length")
    g.add_argument("--nb", type=int, default=3, help="input history length (>= na + 1)")
    g.add_argument("--dyn-hidden", type=int, default=16, help="hidden neurons of the residual net")
    g.add_argument("--dyn-iters", type=int, default=200, help="Adam iterations of free-run training")
    g.add_argument(
        "--window", type=int, default=60, help="free-run training window, steps (Table 3's prediction horizon)"
    )
    g = ap.add_argument_group("deadband state-space model (agents.surrogates.DeadbandSurrogate)")
    g.add_argument("--db-hidden", type=int, default=16, help="hidden neurons of its free-link net")
    g.add_argument("--db-iters", type=int, default=300, help="Adam iterations of free-run training (0 skips it)")
    g.add_argument("--db-window", type=int, default=200, help="free-run training window, steps")
    g = ap.add_argument_group("outputs")
    g.add_argument(
        "--replay-steps",
        type=int,
        default=None,
        help="replay only the first N steps of each reference (0: skip the replays)",
    )
    g.add_argument(
        "--diagnostics",
        type=int,
        default=2,
        help="records per diagnostic dataset (pulley-mode and fast-band excitation); 0 skips them",
    )
    g.add_argument(
        "--models-dir",
        type=Path,
        default=None,
        help="where to save the surrogates (default OUT/models; agents/surrogates/models updates the shipped ones)",
    )
    g.add_argument(
        "--docs", type=Path, default=None, help="also write the report as DOCS/sysid.md with figures in DOCS/sysid/"
    )
    g.add_argument(
        "--render-only",
        action="store_true",
        help="only rewrite DOCS/sysid.md from the metrics stored under DOCS/sysid/ (no run; --out unused)",
    )
    g.add_argument(
        "--no-chain",
        action="store_true",
        help="skip the rigid-chain model (agents.surrogates.ChainSurrogate; skipped anyway where no link ever moves "
        "free, as under gravity)",
    )
    g.add_argument(
        "--no-predictability",
        action="store_true",
        help="skip the plant's own replays with input noise (agents.sysid.predictability) and the "
        "deadband model's free run over growing horizons",
    )
    g.add_argument("--threads", type=int, default=1, help="torch threads")
    g.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    args = ap.parse_args(argv)
    if args.render_only:
        if args.docs is None:
            ap.error("--render-only needs --docs")
        if not _pages().stored_metrics(args.docs):
            ap.error(f"--docs {args.docs}: no metrics stored under {args.docs / 'sysid'} to render from")
        return args
    if args.out is None:
        ap.error("--out is required (unless --render-only)")
    try:
        args.arm_params = parse_params(args.params)
    except ValueError as e:
        ap.error(f"--params: {e}")
    if args.world is None:
        args.world = "paper" if args.arm_params == ArmParams() else "custom"
    if not args.world.replace("-", "").replace("_", "").isalnum():
        ap.error(f"--world must be a plain name (letters, digits, - and _), got {args.world!r}")
    if (why := _bad_flag(args)) is not None:
        ap.error(why)
    return args


_LEAST = {
    "seed": 0,
    "heldout": 1,
    "max_epochs": 1,
    "adam_epochs": 1,
    "na": 1,
    "dyn_hidden": 1,
    "dyn_iters": 1,
    "window": 1,
    "db_hidden": 1,
    "db_iters": 0,
    "db_window": 1,
    "replay_steps": 0,
    "diagnostics": 0,
    "threads": 1,
}
"""The least value of each whole-number flag, by its dest (``--replay-steps`` may also be left out)."""


def _bad_flag(args: argparse.Namespace) -> str | None:
    """What is wrong with the run's flags, naming the flag, or None: every value the stages would
    refuse (or silently read as another) is caught here, before any data are generated."""
    for dest, least in _LEAST.items():
        value = getattr(args, dest)
        if value is not None and value < least:
            return f"--{dest.replace('_', '-')} must be >= {least}, got {value}"
    if args.records < args.heldout + 2:
        return f"--records must be at least --heldout + 2 = {args.heldout + 2} (got {args.records})"
    if args.nb < args.na + 1:
        return f"--nb must be at least --na + 1 = {args.na + 1} (got {args.nb})"
    for flag, value in (
        ("--duration", args.duration),
        ("--adam-time", args.adam_time),
        ("--flip-time", args.flip_time),
    ):
        if not math.isfinite(value) or value <= 0:
            return f"{flag} must be a finite number > 0 s, got {value}"
    for flag, (lo, hi) in (("--amplitude", args.amplitude), ("--f-start", args.f_start), ("--f-end", args.f_end)):
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            return f"{flag} MIN MAX needs 0 < MIN <= MAX, both finite, got {lo:g} {hi:g}"
    steps = int(round(args.duration / args.arm_params.control_dt))
    needs = {  # the stages' least record length, in control steps (a record holds steps + 1 samples)
        f"--nb {args.nb} and --window {args.window} (the dynamic net's free runs)": args.nb + args.window,
        f"the {DEFAULT_HORIZON}-step prediction horizon the state-space models are scored on": DEFAULT_HORIZON + 1,
    }
    if args.db_iters > 0:
        needs[f"--db-window {args.db_window} (the deadband model's free runs)"] = args.db_window + 1
    for what, least in needs.items():
        if steps < least:
            return (
                f"--duration {args.duration:g} s gives records of {steps} steps of {args.arm_params.control_dt:g} s; "
                f"{what} need at least {least}: lengthen --duration or shorten the window"
            )
    try:
        chirp_config(args)
    except ValueError as e:
        return f"the data flags ({', '.join(flag.option for flag in DATA_FLAGS)}): {e}"
    for flag in ("out", "models_dir", "docs"):
        path = getattr(args, flag)
        if path is not None and path.exists() and not path.is_dir():
            return f"--{flag.replace('_', '-')} {path} exists and is not a directory"
    return None


def chirp_config(args: argparse.Namespace) -> sysid_data.ChirpConfig:
    """The excitation the flags ask for."""
    return config_from_flags(sysid_data.ChirpConfig, DATA_FLAGS, args)


def parse_params(text: str | None) -> ArmParams:
    """The ArmParams of ``--params``: a JSON object of field overrides (None: the paper's world).
    Raises ValueError naming the problem (bad JSON, not an object, unknown field, bad value)."""
    if text is None:
        return ArmParams()
    try:
        overrides = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"not valid JSON ({e}): {text!r}") from e
    if not isinstance(overrides, dict):
        raise ValueError(f"must be a JSON object of ArmParams fields, got {type(overrides).__name__}: {text!r}")
    params = ArmParams.from_any(overrides)
    params.pymunk_steps  # noqa: B018 -- a cable the plant cannot step is refused when this is read
    return params


# ---------------------------------------------------------------- publishing
def _pages() -> ModuleType:
    """The renderer of the run's pages, ``benchmarks.reports.sysid``, imported only where a page is
    written: the stages emit data, and every page is rendered in the reports wing, from the stored
    metrics alone. That wing imports nothing from agents, so this one arrow makes no cycle."""
    from benchmarks.reports import sysid

    return sysid


def docs_dir(docs: Path, world: str) -> Path:
    """Where a world's metrics.json and figures are stored under DOCS: sysid/ for the paper's world,
    sysid/WORLD/ for another."""
    return docs / "sysid" if world == "paper" else docs / "sysid" / world


def render_page(docs: Path) -> Path:
    """Write DOCS/sysid.md from the stored metrics alone (``benchmarks.reports.sysid.page_text``)."""
    page = docs / "sysid.md"
    replace_file(page, _pages().page_text(docs).encode())
    return page


def replace_file(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then os.replace it onto ``path``: a run
    killed while publishing leaves the old file or the new one, never half of one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def publish(run: pipeline.Run) -> pipeline.Run:
    """The last stage of the command: OUT/report.md; with ``--docs`` the figures, then the metrics
    they belong to, then the page rendered from those; then OUT/metrics.json."""
    args, metrics, out = run.args, run.metrics, run.out
    (out / "report.md").write_text(_pages().run_report(metrics, "figures"))
    text = jsonio.dumps(metrics, indent=1) + "\n"
    if args.docs is not None:
        stored = docs_dir(args.docs, args.world)
        stored.mkdir(parents=True, exist_ok=True)
        for name in metrics["figures"]:
            replace_file(stored / name, (out / "figures" / name).read_bytes())
        replace_file(stored / "metrics.json", text.encode())
        render_page(args.docs)
    (out / "metrics.json").write_text(text)
    return run


STAGES: tuple[pipeline.Stage, ...] = (*pipeline.STAGES, pipeline.Stage("report", publish, lambda args: 0))
"""The command's stages: the pipeline's, then its pages."""


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    if args.render_only:
        page = render_page(args.docs)
        if not args.no_progress:
            print(f"wrote {page}")
        return {}
    run = pipeline.run(args, chirp_config(args), argv, STAGES)
    if not args.no_progress:
        for t in run.metrics["targets"]:
            print(f"{'met' if t['met'] else 'NOT MET'}: {t['target']}: {t['measured']}")
        print(f"wrote {args.out / 'metrics.json'}, {args.out / 'report.md'}, {pipeline.models_dir(args)}")
    return run.metrics
