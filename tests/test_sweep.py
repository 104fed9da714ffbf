"""The RL tuning sweep: its file resolves, a variant trains, evaluates and resumes, the docs table."""

from __future__ import annotations

import json
import shutil

import pytest
import yaml

from agents.rl.common import load_config
from agents.rl.sweep import SWEEP, load_sweep, main, run_variant, variant_hyperparams, write_docs


def test_shipped_sweep_variants_all_resolve(tmp_path):
    variants = load_sweep(SWEEP)
    assert "base" in variants and len(variants) > 5
    for name, v in variants.items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump(variant_hyperparams(v)))
        cfg = load_config(v["algo"], v["env_id"], path)  # unknown keys would raise here
        assert cfg.algo == v["algo"]
    d = variants["d-256"]
    assert d["env_kwargs"]["amplitude"] == 1.0 and d["transform"]["prev_action"] is True
    assert variant_hyperparams(d)["CDRA-Track-v0"]["td3"]["policy_kwargs"]["net_arch"] == [256, 256]
    assert variant_hyperparams(d)["CDRA-Track-v0"]["env_kwargs"]["duration"] == 5.0  # merged, not replaced


def test_bad_sweep_files_raise(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("variants: {x: {algo: dqn}}\n")
    with pytest.raises(ValueError, match="algo"):
        load_sweep(bad)
    bad.write_text("variants: {x: {transfrom: {}}}\n")
    with pytest.raises(ValueError, match="transfrom"):
        load_sweep(bad)


def test_a_variant_trains_evaluates_resumes_and_refuses_another_config(tmp_path):
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(
        "defaults: {timesteps: 300}\n"
        "variants:\n  tiny: {description: test, env_kwargs: {duration: 0.25}, hyperparams: {learning_starts: 100}}\n"
    )
    variant = load_sweep(sweep)["tiny"]
    out = tmp_path / "runs"
    result = run_variant("tiny", variant, out)
    assert json.loads((out / "tiny" / "result.json").read_text()) == result
    assert set(result["tasks"]) == {"rhombus", "circle"} and result["tasks"]["circle"]["mse"] > 0
    model = out / "tiny" / "model.zip"
    stamp = model.stat().st_mtime_ns
    assert run_variant("tiny", variant, out) == result and model.stat().st_mtime_ns == stamp
    changed = {**variant, "hyperparams": {"learning_starts": 50}}
    with pytest.raises(ValueError, match="another configuration"):
        run_variant("tiny", changed, out)
    docs = tmp_path / "docs" / "rl_tuning.md"
    record = tmp_path / "docs" / "rl_tuning" / "sweep.json"
    record.parent.mkdir(parents=True)
    record.write_text(json.dumps({"notes": "- read by hand"}))
    write_docs([result], out, docs, "python -m agents.rl.sweep")
    page = docs.read_text()
    assert "| tiny | td3 | 300 | 0 |" in page and "- read by hand" in page  # the record's notes are kept
    assert json.loads(record.read_text())["results"] == [result]
    assert (tmp_path / "docs" / "rl_tuning" / "learning_curves.png").exists()
    # the page is a pure render of its record: without the runs it comes out the same
    shutil.rmtree(out)
    docs.write_text("")
    assert main(["--render-only", "--docs", str(docs)]) == 0
    assert docs.read_text() == page


def test_cli_lists_variants_and_names_unknown_ones(capsys, tmp_path):
    assert main(["--list"]) == 0
    assert "base: td3 100,000 steps" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--only", "no-such-variant"])
    assert "no-such-variant" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--render-only", "--docs", str(tmp_path / "page.md")])
    assert "sweep.json" in capsys.readouterr().err
