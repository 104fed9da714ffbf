"""The RL tuning pages are pure renders of the records committed beside them."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.rl.sweep import load_record, render

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.mark.parametrize("page", ["rl_tuning.md", "rl_tuning_accel.md"])
def test_rl_tuning_page_is_rendered_from_its_record(page):
    """python -m agents.rl.sweep --render-only --docs docs/PAGE rewrites the page byte for byte."""
    path = DOCS / page
    assert render(load_record(path), path) == path.read_text(), f"re-render {path} from its sweep.json"
