"""docs/physics_measurements.md and docs/benchmarks.md are rendered from the JSON beside them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks import env_speed
from benchmarks.reports import env_speed as env_speed_page
from benchmarks.reports import physics_measurements

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.mark.parametrize(
    ("page", "render"),
    [("physics_measurements.md", physics_measurements.render), ("benchmarks.md", env_speed_page.render)],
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
    text = env_speed_page.render(data)
    assert "96 CPUs" in text and "on elsewhere" in text and "2-core" not in text


@pytest.mark.parametrize(
    ("module", "flags", "named"),
    [
        ("env_speed", ["--steps", "0"], "--steps"),
        ("env_speed", ["--repeats", "0"], "--repeats"),
        ("env_speed", ["--batch-steps", "0"], "--batch-steps"),
        ("env_speed", ["--out", "{tmp}"], "--out"),  # a directory: the page would be written after measuring
        ("env_speed", ["--out", "{tmp}/b.json"], "--out"),  # the page would overwrite its own JSON
        ("env_speed", ["--render-only", "--out", "{tmp}/b.md"], "--render-only"),
        ("env_speed", ["--baseline", "no-such-revision", "--out", "{tmp}/b.md"], "--baseline"),
        ("physics_checks", ["--substeps", "0"], "--substeps"),
        ("physics_checks", ["--substeps", "2", "1001"], "--substeps 1001"),
        ("physics_checks", ["--steps", "5"], "--steps"),
        ("physics_checks", ["--out", "{tmp}"], "--out"),
        ("physics_checks", ["--out", "{tmp}/p.json"], "--out"),
        ("physics_checks", ["--render-only", "--out", "{tmp}/p.md"], "--render-only"),
        ("presets", ["--out", "{tmp}/file"], "--out"),
        ("presets", ["--steps", "0", "--out", "{tmp}"], "--steps"),
        ("presets", ["--render-only", "--out", "{tmp}"], "--render-only"),
    ],
)
def test_the_page_clis_refuse_a_bad_flag_before_measuring(tmp_path, capsys, monkeypatch, module, flags, named):
    import importlib

    cli = importlib.import_module(f"benchmarks.{module}")

    def no_work(*args, **kwargs):
        raise AssertionError("the measurement started before the flags were checked")

    monkeypatch.setattr(cli, "measure", no_work)
    (tmp_path / "file").write_text("")
    with pytest.raises(SystemExit) as exc:
        cli.main([f.format(tmp=tmp_path) for f in flags])
    assert exc.value.code == 2
    assert named in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
