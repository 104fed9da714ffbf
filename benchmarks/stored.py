"""Measure, store, render: how a page in docs/ is written from the JSON committed beside it.

A page's script measures into a dict, ``write`` stores it as ``<page>.json`` beside ``<page>.md``
and renders the page from it; with ``render_only`` it renders from the stored JSON alone, so the
page can be rebuilt byte for byte without measuring again.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from collections.abc import Callable
from pathlib import Path


def machine() -> dict:
    """The facts a speed figure depends on, as a page may state them."""
    return {
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
    }


def write(page: Path, measure: Callable[[], dict], render: Callable[[dict], str], render_only: bool) -> dict:
    """Measure (unless ``render_only``), store the data as ``page`` with a .json suffix, write the
    page rendered from it and print it. Returns the data. The page is rendered before either file is
    written, and each is replaced whole (``benchmarks.pages.replace_text``): a run killed or failing
    while writing leaves the old data and page, or the new data beside a page it renders to."""
    from benchmarks.pages import replace_text

    path = page.with_suffix(".json")
    data = json.loads(path.read_text()) if render_only else measure()
    text = render(data)
    if not render_only:
        replace_text(path, json.dumps(data, indent=1) + "\n")
    replace_text(page, text)
    print(text)
    return data


def load_or_measure(path: Path, measure: Callable[[], dict], render_only: bool) -> dict:
    """The data stored at ``path`` (``render_only``), or ``measure()``'s, stored at ``path`` before
    the caller renders its page from them (for a page rendered from more than ``path``; one page
    from its own JSON alone is ``write``)."""
    from benchmarks.pages import replace_text

    if render_only:
        return json.loads(path.read_text())
    data = measure()
    replace_text(path, json.dumps(data, indent=1) + "\n")
    return data


def add_arguments(parser: argparse.ArgumentParser, page: str) -> None:
    """The options every page script takes: ``--out`` (the page, default ``page``) and ``--render-only``."""
    parser.add_argument(
        "--out", type=Path, default=Path(page), help=f"page to write, its JSON beside it (default {page})"
    )
    parser.add_argument("--render-only", action="store_true", help="rebuild the page from its JSON without measuring")
