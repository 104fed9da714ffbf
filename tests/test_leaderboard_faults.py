"""Faults of the leaderboard and of RL training/loading: resume under another spec, foreign files
in --out, concurrent runs, truncated checkpoints, orphaned workers, exit codes, clear errors."""

from __future__ import annotations

import json
import shutil

import pytest
import yaml

from agents.rl.common import HYPERPARAMS


def _tiny_yaml(tmp_path, duration=0.25):
    data = yaml.safe_load(HYPERPARAMS.read_text())
    data["CDRA-Track-v0"]["env_kwargs"]["duration"] = duration
    path = tmp_path / "hp.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


# ---------------------------------------------------------------------------- checkpoints
def test_resume_skips_a_truncated_checkpoint_with_a_warning_naming_it(tmp_path):
    from agents.rl.train import train

    kw = dict(
        progress_bar=False,
        hyperparams=_tiny_yaml(tmp_path),
        overrides={"learning_starts": 100, "batch_size": 32},
        checkpoint_freq=100,
    )
    out = tmp_path / "sac"
    train("sac", "CDRA-Track-v0", 300, seed=0, out=out, **kw)
    names = sorted(p.name for p in (out / "checkpoints").glob("rl_model_*_steps.zip"))
    assert names == [f"rl_model_{n}_steps.zip" for n in (100, 200, 300)]
    assert not list((out / "checkpoints").glob(".tmp-*")) and not list(out.glob(".tmp-*"))
    (out / "model.zip").unlink()
    (out / "config.json").unlink()  # as if killed while writing the 300-step checkpoint
    newest = out / "checkpoints" / "rl_model_300_steps.zip"
    _truncate(newest)
    with pytest.warns(RuntimeWarning, match=f"skipping checkpoint {newest}"):
        meta = train("sac", "CDRA-Track-v0", 400, seed=0, out=out, resume=True, **kw)
    assert meta["resumed_from"] == 200 and meta["num_timesteps"] == 400
    assert (out / "model.zip").exists()


def test_an_interrupted_checkpoint_save_leaves_no_checkpoint_file(tmp_path):
    from agents.rl.train import latest_checkpoint, save_checkpoint

    class Dying:
        num_timesteps = 500

        def save(self, path):
            path.write_bytes(b"PK half a zip")
            raise KeyboardInterrupt  # killed in the middle of writing

    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(Dying(), tmp_path)
    assert latest_checkpoint(tmp_path) is None
    assert list((tmp_path / "checkpoints").iterdir()) == []


# ---------------------------------------------------------------------------- loading RL agents
@pytest.fixture
def sac_copy(tmp_path):
    """The shipped SAC checkpoint (zip + json) copied into tmp_path."""
    from agents.rl.policy import shipped_checkpoint

    src = shipped_checkpoint("sac")
    zip_, cfg = tmp_path / "sac-copy.zip", tmp_path / "sac-copy.json"
    shutil.copy(src, zip_)
    shutil.copy(src.with_suffix(".json"), cfg)
    return zip_, cfg


def _edit_config(path, edit):
    meta = json.loads(path.read_text())
    edit(meta)
    path.write_text(json.dumps(meta))


def test_a_truncated_model_zip_is_a_value_error_naming_it(sac_copy):
    import agents

    zip_, _ = sac_copy
    _truncate(zip_)
    with pytest.raises(ValueError, match=f"{zip_}: not a zip file .*truncated"):
        agents.make("sac", path=zip_)
    zip_.write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match="not a zip file"):
        agents.make("sac", path=zip_)


def test_a_zip_that_is_not_an_sb3_model_is_a_value_error_naming_it(sac_copy):
    import zipfile

    import agents

    zip_, _ = sac_copy
    zip_.unlink()
    with zipfile.ZipFile(zip_, "w") as z:
        z.writestr("readme.txt", "hello")
    with pytest.raises(ValueError, match=f"{zip_}: not a zip file of an SB3 model .*no 'data' entry"):
        agents.make("sac", path=zip_)
    with zipfile.ZipFile(zip_, "w") as z:
        z.writestr("data", "{not json")
    with pytest.raises(ValueError, match=f"{zip_}: not a loadable sac model"):
        agents.make("sac", path=zip_)


def test_an_unreadable_or_incomplete_config_is_a_value_error_naming_it(sac_copy):
    import agents

    zip_, cfg = sac_copy
    original = cfg.read_text()
    cfg.write_text(original[: len(original) // 2])
    with pytest.raises(ValueError, match=f"{cfg}: unreadable config JSON"):
        agents.make("sac", path=zip_)
    cfg.write_text("[1, 2]")
    with pytest.raises(ValueError, match="no training config"):
        agents.make("sac", path=zip_)
    for key in ("algo", "env_kwargs"):
        cfg.write_text(original)
        _edit_config(cfg, lambda m, key=key: m["config"].pop(key))
        with pytest.raises(ValueError, match=f"{cfg}: the config lacks {key}"):
            agents.make("sac", path=zip_)
    cfg.write_text(original)
    _edit_config(cfg, lambda m: m["config"]["transform"].update(not_a_field=1))
    with pytest.raises(ValueError, match=f"{cfg}: not a training config"):
        agents.make("sac", path=zip_)


def test_a_config_of_another_algo_is_a_value_error(sac_copy):
    import agents

    zip_, cfg = sac_copy
    _edit_config(cfg, lambda m: m["config"].update(algo="td3"))
    with pytest.raises(ValueError, match="says algo 'td3' but 'sac' was asked for"):
        agents.make("sac", path=zip_)


def test_a_config_whose_observation_does_not_fit_the_model_is_a_value_error(sac_copy):
    import agents

    zip_, cfg = sac_copy
    _edit_config(cfg, lambda m: m["config"]["transform"].update(preview_length=4))
    with pytest.raises(ValueError, match="takes observations of shape .* its config .* gives"):
        agents.make("sac", path=zip_)
    _edit_config(cfg, lambda m: m["config"]["transform"].update(preview_length=10, prev_action=True))
    with pytest.raises(ValueError, match="observations of shape"):
        agents.make("sac", path=zip_)
    _edit_config(cfg, lambda m: m["config"]["transform"].update(prev_action=False))
    assert agents.make("sac", path=zip_).cfg.algo == "sac"  # the untouched copy loads
