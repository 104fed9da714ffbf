"""docs/physics_measurements.md and docs/benchmarks.md are rendered from the JSON beside them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks import env_speed, physics_checks

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.mark.parametrize(
    ("page", "render"), [("physics_measurements.md", physics_checks.render), ("benchmarks.md", env_speed.render)]
)
def test_page_is_its_json_rendered(page, render):
    data = json.loads((DOCS / page).with_suffix(".json").read_text())
    assert render(data) == (DOCS / page).read_text()


def test_render_only_rebuilds_the_page_without_measuring(tmp_path):
    page = tmp_path / "benchmarks.md"
    page.with_suffix(".json").write_text((DOCS / "benchmarks.json").read_text())
    env_speed.main(["--render-only", "--out", str(page)])
    assert page.read_text() == (DOCS / "benchmarks.md").read_text()


def test_the_machine_the_speed_page_names_is_the_one_its_json_recorded():
    data = json.loads((DOCS / "benchmarks.json").read_text())
    data["machine"] = {**data["machine"], "cpus": 96, "processor": "elsewhere"}
    text = env_speed.render(data)
    assert "96 CPUs" in text and "on elsewhere" in text and "2-core" not in text


@pytest.mark.slow
def test_env_speed_measures_on_a_tiny_budget_and_writes_only_where_told(tmp_path):
    page = tmp_path / "benchmarks.md"
    env_speed.main(["--steps", "20", "--repeats", "1", "--batch-steps", "40", "--baseline", "", "--out", str(page)])
    data = json.loads(page.with_suffix(".json").read_text())
    assert set(data["batch"]) == {str(n) for n in env_speed.BATCH_SIZES}
    assert data["compile_s"]["first run (empty cache)"] > 0
    assert "## Targets" in page.read_text()
