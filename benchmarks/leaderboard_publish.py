"""Publishing a leaderboard run into docs/: the pages, their record and figures, and when it is refused.

``publish`` copies a finished run (its ``leaderboard.json`` and figures) into docs/ and renders
docs/leaderboard.md, docs/leaderboard.html and docs/reproduction.md from it, unless
``publish_refusals`` finds a reason not to (a failed job, another scope than the published
board's) and it is not forced: then ``PublishRefused``. ``install_board`` is the one writer of the
published board, here and in ``benchmarks.submit``: every file is staged beside its place and
moved there, so that a publish killed while writing leaves the published board as it was.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from benchmarks.jobs import write_json_atomic
from benchmarks.leaderboard_record import read_board
from benchmarks.reports.leaderboard import FIGURE_MANIFEST, our_figures, render_markdown
from benchmarks.reports.leaderboard_html import assets_for, render_html

REPO = Path(__file__).resolve().parents[1]
SCOPE_KEYS = ("budget", "seeds", "agents", "tasks", "train_steps", "heldout_seeds", "heldout_duration", "max_steps")
"""The meta keys that say what a board covers: a run that differs from the published board in any
of them replaces it only with --publish-anyway."""
_STAGED = ".publish.tmp"
"""The suffix of the files a publish writes before it moves them into place (hidden: .NAME.PID.publish.tmp)."""


class PublishRefused(ValueError):
    """Publishing would replace the published board with a run that failed or covers another
    scope, and --publish-anyway was not given; ``data`` is the run's record when it ran."""

    def __init__(self, message: str, data: dict | None = None) -> None:
        super().__init__(message)
        self.data = data


def publish_refusals(meta: dict[str, Any], failed: list[dict], docs: Path) -> list[str]:
    """Why publishing a run (its meta and failed jobs) into ``docs`` needs --publish-anyway: its
    failed jobs, each way its scope (SCOPE_KEYS) differs from the published board's
    (docs/leaderboard/leaderboard.json), a published board that is unreadable. Empty: it may."""
    reasons = []
    if failed:
        reasons.append(f"{len(failed)} job(s) did not finish ok ({_names([f['id'] for f in failed], 3)})")
    path = docs / "leaderboard" / "leaderboard.json"
    if not path.exists():
        return reasons
    old, fault = read_board(path)
    if fault:
        return [*reasons, f"the published board is not a valid record ({fault})"]
    old_meta = old["meta"]
    for key in SCOPE_KEYS:
        a, b = old_meta.get(key), meta.get(key)
        if key in ("agents", "tasks"):
            gone = [x for x in a if x not in b]
            new = [x for x in b if x not in a]
            if gone:
                subs = old_meta.get("merged") if isinstance(old_meta.get("merged"), list) else []
                merged = [x for x in gone if x in {m.get("agent") for m in subs if isinstance(m, dict)}]
                note = f"; merged by benchmarks.submit: {_names(merged)}, merge them again after" if merged else ""
                reasons.append(f"it lacks {len(gone)} of the published board's {key} ({_names(gone)}{note})")
            if new:
                reasons.append(f"{key} not on the published board ({_names(new)})")
        elif a != b and (key == "budget" or old_meta["budget"] == meta["budget"]):
            reasons.append(f"{key} {b!r} where the published board has {a!r}")
    return reasons


def _names(names: list[str], most: int = 6) -> str:
    return ", ".join(names[:most]) + (", ..." if len(names) > most else "")


def _summary(data: dict) -> str:
    meta = data["meta"]
    return (
        f"{meta['budget']} budget, {meta['seeds']} seed(s), {len(meta['agents'])} agent(s), {len(meta['tasks'])} "
        f"task(s), {len(data['rows'])} result(s), {len(data['failed'])} failed job(s), {meta['date']}, "
        f"git {meta['git_revision'][:12]}"
    )


def _stage(final: Path, write: Callable[[Path], object]) -> Path:
    tmp = final.with_name(f".{final.name}.{os.getpid()}{_STAGED}")
    write(tmp)
    return tmp


def install_board(docs: Path, data: dict[str, Any], figures: dict[str, Path], final: list[str]) -> list[str]:
    """Write the board ``data`` into ``docs``: the ``figures`` (name -> file to copy) into
    docs/leaderboard/, its leaderboard.json, leaderboard.md, leaderboard.html (with its style and script,
    ``ASSETS``) and reproduction.md.
    Every file is written beside its place first and then moved there (os.replace), the figures
    before the pages that show them; the figures of the earlier board not in ``final`` (the figure
    names the board ends with) are removed last. Returns the earlier board's figure names."""
    from benchmarks.reports.reproduction import render_page as render_reproduction

    target = docs / "leaderboard"
    for d in (docs, target):  # what a killed publish or merge staged
        for tmp in d.glob(f".*{_STAGED}"):
            tmp.unlink()
    earlier = our_figures(target)
    staged: dict[Path, Path] = {}
    try:
        target.mkdir(parents=True, exist_ok=True)
        for name, source in figures.items():
            staged[target / name] = _stage(target / name, lambda t, f=source: shutil.copy2(f, t))
        pages = {
            target / "leaderboard.json": json.dumps(data, indent=1, allow_nan=True),
            docs / "leaderboard.md": render_markdown(data, target.name),
            docs / "leaderboard.html": render_html(data, target.name),
            docs / "reproduction.md": render_reproduction(docs, data),
        }
        for path, text in pages.items():
            staged[path] = _stage(path, lambda t, text=text: t.write_text(text))
        for path, source in assets_for(docs).items():  # the page's style and script, into another docs dir
            staged[path] = _stage(path, lambda t, f=source: shutil.copyfile(f, t))
        # a kill from here on leaves every figure listed: the next publish removes the unused ones
        write_json_atomic(target / FIGURE_MANIFEST, {"files": sorted({*earlier, *final})})
        for path, tmp in staged.items():
            os.replace(tmp, path)
    finally:
        for tmp in staged.values():
            tmp.unlink(missing_ok=True)
    for name in sorted(set(earlier) - set(final)):
        (target / name).unlink(missing_ok=True)
    write_json_atomic(target / FIGURE_MANIFEST, {"files": sorted(final)})
    return earlier


def publish(out: Path, docs: Path = REPO / "docs", anyway: bool = False) -> list[str]:
    """Copy a finished run into docs/: leaderboard.md and leaderboard.html (figure links rewritten)
    with their figures in docs/leaderboard/ (replacing the figures an earlier publish put there, no
    other file), then regenerate docs/reproduction.md. Returns the lines saying what it replaced.

    PublishRefused, before anything in ``docs`` is touched, when ``publish_refusals`` finds a
    reason and not ``anyway``; ValueError naming the file when the run's record is not valid.
    Every file is written beside its place first and then moved there (os.replace), the new
    figures before the pages that show them, the old figures removed last: a publish killed
    while writing leaves the published pages and data as they were (``install_board``)."""
    data, fault = read_board(out / "leaderboard.json")
    if fault:
        raise ValueError(f"nothing published: {fault}")
    target = docs / "leaderboard"
    published = target / "leaderboard.json"
    reasons = publish_refusals(data["meta"], data["failed"], docs)
    if reasons and not anyway:
        raise PublishRefused(
            f"not published into {docs}: " + "; ".join(reasons) + ". The published board stays as it was; "
            "--publish-anyway publishes this run all the same (rerunning the failed jobs is --resume)",
            data,
        )
    old, old_fault = read_board(published) if published.exists() else (None, "no earlier board")
    names = our_figures(out / "figures")
    absent = [n for n in names if not (out / "figures" / n).is_file()]
    if absent:
        raise ValueError(f"nothing published: {out / 'figures'} lists {absent[0]}, which is not there")
    earlier = install_board(docs, data, {n: out / "figures" / n for n in names}, names)
    lines = [
        f"published {out} into {docs} ({_summary(data)}), replacing "
        + (f"the board of {_summary(old)}" if old else old_fault)
        + f"; {len(names)} figure(s) written, {len(set(earlier) - set(names))} removed"
    ]
    lines += [f"published despite: {r}" for r in reasons]
    return lines
