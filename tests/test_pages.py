"""Every generated page of docs/ re-rendered from its stored data, byte for byte."""

from __future__ import annotations

import json
import math
import shutil

import pytest

from benchmarks.pages import DOCS, PAGES, stale


@pytest.mark.parametrize("page", PAGES, ids=[p.page for p in PAGES])
def test_page_is_its_data_rendered(page):
    assert (DOCS / page.page).read_text() == page.render_text(), (
        f"docs/{page.page} differs from what {', '.join(page.data)} renders to: "
        f"run `python -m benchmarks.pages` (or `{page.command}`)"
    )


def test_a_changed_number_in_the_data_shows_on_the_page(tmp_path):
    docs = tmp_path / "docs"
    shutil.copytree(DOCS, docs, ignore=shutil.ignore_patterns("*.png"))
    assert stale(docs) == []
    path = docs / "presets.json"
    data = json.loads(path.read_text())
    data["speed"]["default_steps_per_s"] *= 2
    path.write_text(json.dumps(data))
    assert stale(docs) == ["presets.md"]


def test_the_stored_leaderboard_aggregates_are_those_of_its_rows():
    from benchmarks.aggregate import summarize

    data = json.loads((DOCS / "leaderboard" / "leaderboard.json").read_text())
    cells = {(c["agent"], c["task"]): c for c in data["cells"]}
    scores: dict[tuple[str, str], list[float]] = {}
    for r in data["rows"]:
        scores.setdefault((r["agent"], r["task"]), []).append(r["mse"])
    assert set(cells) == set(scores)
    multi = sorted(k for k, v in scores.items() if len(v) > 1)
    for key in multi[:: max(1, len(multi) // 4)]:  # a few cells: rliable's bootstrap takes ~1 s each
        s = summarize(scores[key])
        for field in ("n", "mean", "std", "iqm", "ci_low", "ci_high"):
            assert cells[key][field] == pytest.approx(getattr(s, field)), (key, field)
    single = next(k for k, v in scores.items() if len(v) == 1)
    assert cells[single]["ci_low"] is None and not math.isnan(cells[single]["mean"])
