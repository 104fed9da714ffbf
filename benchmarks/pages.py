"""Every generated page of docs/ with the stored data it is rendered from and its pure render.

A page is measured once, stored as JSON committed beside it, and rendered from that JSON alone (no
clock, no git, no measurement), so that ``python -m benchmarks.pages`` rebuilds every page without
rerunning anything and ``tests/test_pages.py`` fails when a page and its data disagree. Figures are
not re-rendered here. Adding a page is one ``Page`` line in ``PAGES``.

    python -m benchmarks.pages            # rewrite every page from its data
    python -m benchmarks.pages --check    # exit 1 listing the pages that differ
"""

from __future__ import annotations

import argparse
import importlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"


@dataclass(frozen=True)
class Page:
    """One generated page: its path and its data's, relative to docs/, and its render."""

    page: str
    data: tuple[str, ...]
    """The stored JSON files the page is rendered from."""
    render: str
    """``module:function`` taking the docs dir and returning the page's text."""
    command: str
    """The command that measures the data and writes the page."""

    def render_text(self, docs: Path = DOCS) -> str:
        module, _, name = self.render.partition(":")
        fn: Callable[[Path], str] = getattr(importlib.import_module(module), name)
        return fn(docs)


PAGES: tuple[Page, ...] = (
    Page("leaderboard.md", ("leaderboard/leaderboard.json",), "benchmarks.reports.leaderboard:render_page",
         "python -m benchmarks.leaderboard --budget quick --out DIR --publish"),
    Page("leaderboard.html", ("leaderboard/leaderboard.json",), "benchmarks.reports.leaderboard_html:render_page",
         "python -m benchmarks.leaderboard --budget quick --out DIR --publish"),
    Page("reproduction.md", ("sysid/metrics.json", "mpc/results.json", "leaderboard/leaderboard.json"),
         "benchmarks.reports.reproduction:render_page", "python -m benchmarks.reproduction"),
    Page("mpc.md", ("mpc/results.json", "mpc/speed.json", "mpc/adaptive/corners-a.json"), "benchmarks.reports.mpc:render_page",
         "python -m benchmarks.mpc_report; python -m benchmarks.mpc_speed"),
    Page("mpc_adaptive.md", ("mpc/adaptive/randomized.json", "mpc/adaptive/randomized-noshift.json",
                             "mpc/adaptive/track.json", "mpc/adaptive/corners-a.json", "mpc/adaptive/corners-b.json",
                             "mpc/adaptive/worlds.json", "mpc/adaptive/worlds-soft.json", "mpc/adaptive/speed.json",
                             "leaderboard/leaderboard.json"),
         "benchmarks.reports.mpc_adaptive:render_page", "python -m benchmarks.mpc_adaptive"),
    Page("presets.md", ("presets.json",), "benchmarks.reports.presets:render_page", "python -m benchmarks.presets"),
    Page("accel_limit.md", ("accel_limit.json", "rl_track_tuning/validation.jsonl"), "benchmarks.reports.accel_limit:render_page", "python -m benchmarks.accel_limit"),
    Page("rl_track_tuning.md", ("rl_track_tuning/sac-CDRA-Track-v0.json", "rl_track_tuning/validation.jsonl", "rl_track_tuning/board_runs.jsonl"), "benchmarks.reports.rl_tuning:render_page",
         "python -m agents.rl.tune --algo sac --env CDRA-Track-v0 --trials 12 --timesteps 20000 --out runs/tune"),
    Page("rl_tuning.md", ("rl_tuning/sweep.json",), "benchmarks.reports.rl_tuning:render_tuning_page",
         "python -m agents.rl.sweep --out runs/sweep --docs docs/rl_tuning.md"),
    Page("rl_tuning_accel.md", ("rl_tuning_accel/sweep.json",), "benchmarks.reports.rl_tuning:render_tuning_accel_page",
         "python -m agents.rl.sweep --variants agents/rl/sweep_accel.yaml --out runs/sweep --docs docs/rl_tuning_accel.md"),
    Page("physics_measurements.md", ("physics_measurements.json",), "benchmarks.reports.physics_measurements:render_page",
         "python -m benchmarks.physics_checks"),
    Page("benchmarks.md", ("benchmarks.json",), "benchmarks.reports.env_speed:render_page", "python -m benchmarks.env_speed"),
    Page("sysid.md", ("sysid/metrics.json", "sysid/horizontal/metrics.json"), "benchmarks.reports.sysid:page_text",
         "python -m agents.sysid --out DIR --docs docs; python -m agents.sysid --params '{\"gravity\": 0}' "
         "--world horizontal --out DIR --docs docs"),
)  # fmt: skip
"""The generated pages (reproduction.md also reads docs/mpc/*/metrics.json, and says "not yet
measured" for what is absent)."""


def replace_text(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then os.replace it onto ``path``: a run
    killed while writing leaves the old file or the new one, never half of one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def page_path_problem(page: Path) -> str | None:
    """Why ``page`` cannot be written as a page with its JSON beside it (``page`` with a .json suffix),
    or None: it is a directory, or its name would make the page and its JSON one file."""
    if page.is_dir():
        return f"{page} is a directory: name the page to write (e.g. {page / 'page.md'})"
    if page.suffix == ".json":
        return f"{page} names the page's JSON, which goes beside the page: name the page ({page.with_suffix('.md')})"
    return None


def stale(docs: Path = DOCS) -> list[str]:
    """The pages whose file differs from what their data renders to."""
    out = []
    for page in PAGES:
        path = docs / page.page
        if not path.exists() or path.read_text() != page.render_text(docs):
            out.append(page.page)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.pages", description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 listing the pages that differ")
    args = ap.parse_args(argv)
    if args.check:
        bad = stale()
        for name in bad:
            print(f"docs/{name} differs from its data: rerender with `python -m benchmarks.pages`")
        return 1 if bad else 0
    for page in PAGES:
        replace_text(DOCS / page.page, page.render_text())
        print(f"docs/{page.page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
