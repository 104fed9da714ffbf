"""Faults of the leaderboard and of RL training/loading: resume under another spec, foreign files
in --out, concurrent runs, truncated checkpoints, orphaned workers, exit codes, clear errors."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import benchmarks.jobs as jobs
import benchmarks.leaderboard as lb
import benchmarks.leaderboard_plan as lb_plan
import benchmarks.leaderboard_publish as lb_publish
import benchmarks.leaderboard_record as lb_record
import benchmarks.leaderboard_runner as lb_runner
from benchmarks.jobs import job_id

TINY = lb_plan.BUDGETS["tiny"]
REPO = lb.REPO


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


# ---------------------------------------------------------------------------- checkpoints
def test_resume_skips_a_truncated_checkpoint_with_a_warning_naming_it(tmp_path, tiny_hyperparams):
    from agents.rl.train import train

    kw = dict(
        progress_bar=False,
        hyperparams=tiny_hyperparams("sac"),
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
    assert meta["skipped_checkpoints"] == ["rl_model_300_steps.zip"]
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


# ---------------------------------------------------------------------------- --resume
def _count_calls(monkeypatch) -> list[str]:
    calls: list[str] = []
    real = lb_runner.run_job
    monkeypatch.setattr(lb_runner, "run_job", lambda job: calls.append(job_id(job)) or real(job))
    return calls


def test_resume_under_another_budget_reruns_every_job_whose_spec_changed(tmp_path, monkeypatch, capsys):
    out = tmp_path / "lb"
    args = ["--agents", "hold", "ppo", "--tasks", "heldout", "--workers", "1", "--out", str(out)]
    assert lb.main(["--budget", "tiny", *args]) == 0
    first = json.loads((out / "jobs" / "train__ppo__CDRA-Track-v0__s0.json").read_text())
    assert first["git_revision"] and first["job"]["steps"] == 128 and first["job"]["config"]["algo"] == "ppo"
    other = dataclasses.replace(TINY, name="tiny2", heldout_duration=0.3, train_steps={**TINY.train_steps, "ppo": 160})
    monkeypatch.setitem(lb_plan.BUDGETS, "tiny2", other)
    calls = _count_calls(monkeypatch)
    capsys.readouterr()
    assert lb.main(["--budget", "tiny2", "--resume", *args]) == 0
    ids = ["train__ppo__CDRA-Track-v0__s0", "eval__hold__heldout__s0", "eval__ppo__heldout__s0"]
    assert sorted(calls) == sorted(ids)  # nothing of the tiny run is reused
    err = capsys.readouterr().err
    assert "reused 0 finished jobs" in err
    assert "rerun eval__hold__heldout__s0: spec changed (heldout_duration)" in err
    assert "rerun train__ppo__CDRA-Track-v0__s0: spec changed (steps)" in err
    data = json.loads((out / "leaderboard.json").read_text())
    assert data["meta"]["reused"] == [] and set(data["meta"]["rerun"]) == set(ids)
    assert {r["agent"]: r["training_steps"] >= 160 for r in data["rows"]}["ppo"]
    res = json.loads((out / "jobs" / "eval__hold__heldout__s0.json").read_text())
    assert res["job"]["heldout_duration"] == 0.3
    assert len(list((out / "models").iterdir())) == 2  # the tiny model is not trained over

    calls.clear()
    assert lb.main(["--budget", "tiny2", "--resume", *args]) == 0
    assert calls == [] and "reused 3 finished jobs" in capsys.readouterr().err
    assert json.loads((out / "leaderboard.json").read_text())["meta"]["reused"] == sorted(ids)


def test_resume_reruns_a_training_whose_model_is_gone_and_its_evaluations(tmp_path, monkeypatch):
    out = tmp_path / "lb"
    lb_runner.run(TINY, out, agents=["ppo"], tasks=["heldout"], quiet=True)
    (model_dir,) = (out / "models").iterdir()
    (model_dir / "model.zip").unlink()
    calls = _count_calls(monkeypatch)
    data = lb_runner.run(TINY, out, agents=["ppo"], tasks=["heldout"], resume=True, quiet=True)
    assert calls == ["train__ppo__CDRA-Track-v0__s0", "eval__ppo__heldout__s0"]
    assert "no model" in data["meta"]["rerun"]["train__ppo__CDRA-Track-v0__s0"]
    assert "runs again" in data["meta"]["rerun"]["eval__ppo__heldout__s0"]


def test_a_model_dir_of_another_spec_is_never_trained_over(tmp_path):
    train, _ = lb_plan.plan(TINY, tmp_path, ["sac"], ["heldout"], 1)
    job = train[0]
    jobs.claim_model_dir(job)
    with pytest.raises(ValueError, match="another spec .*steps"):
        jobs.claim_model_dir({**job, "steps": 999})
    foreign = tmp_path / "foreign"
    (foreign / "x").mkdir(parents=True)
    with pytest.raises(ValueError, match="not written by the leaderboard"):
        jobs.claim_model_dir({**job, "dir": str(foreign)})


# ---------------------------------------------------------------------------- damaged or hand-edited results
@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished tiny run of hold on rhombus (copy it before editing)."""
    out = tmp_path_factory.mktemp("finished") / "lb"
    lb_runner.run(TINY, out, agents=["hold"], tasks=["rhombus"], quiet=True)
    return out


HOLD = "eval__hold__rhombus__s0"
RESUME = ["--budget", "tiny", "--agents", "hold", "--tasks", "rhombus", "--workers", "1", "--resume", "--out"]


def _edit_result(edit):
    def apply(path):
        res = json.loads(path.read_text())
        edit(res)
        path.write_text(json.dumps(res))

    return apply


DAMAGES = {
    "mse None": (_edit_result(lambda r: r.update(mse=None)), "mse is None, not a finite number >= 0"),
    "no mse": (_edit_result(lambda r: r.pop("mse")), "no 'mse'"),
    "mse garbage": (_edit_result(lambda r: r.update(mse="garbage")), "mse is 'garbage', not a finite number >= 0"),
    "mse negative": (_edit_result(lambda r: r.update(mse=-1.0)), "mse is -1.0, not a finite number >= 0"),
    "mse NaN": (_edit_result(lambda r: r.update(mse=float("nan"))), "mse is nan, not a finite number >= 0"),
    "steps many": (_edit_result(lambda r: r.update(steps="many")), "steps is 'many', not an int >= 0"),
    "steps bool": (_edit_result(lambda r: r.update(steps=True)), "steps is True, not an int >= 0"),
    "slack negative": (
        _edit_result(lambda r: r.update(time_slack_s=-0.5)),
        "time_slack_s is -0.5, not a finite number >= 0",
    ),
    "no action mode": (_edit_result(lambda r: r.pop("action_mode")), "action_mode is None, not a string"),
    "status": (_edit_result(lambda r: r.update(status="fine")), "status is 'fine', not 'ok'"),
    "job": (_edit_result(lambda r: r.update(job=[1])), "no job spec of kind 'train' or 'eval'"),
    "id": (_edit_result(lambda r: r.update(id="eval__other")), "id 'eval__other' is not its job's id"),
    "a list": (lambda p: p.write_text("[]"), "a JSON list, not a job result"),
    "half a JSON": (lambda p: p.write_text('{"mse": '), "unreadable (JSONDecodeError"),
    "half an episode": (
        lambda p: _truncate(p.parents[1] / "episodes" / f"{HOLD}.npz"),
        f"its episode {{out}}/episodes/{HOLD}.npz is unreadable (BadZipFile",
    ),
    "no episode": (
        lambda p: (p.parents[1] / "episodes" / f"{HOLD}.npz").unlink(),
        f"its episode {{out}}/episodes/{HOLD}.npz is missing",
    ),
    "short episode": (
        lambda p: np.savez(p.parents[1] / "episodes" / f"{HOLD}.npz", **{**_episode(p), "ee_pos": np.zeros((3, 2))}),
        "ee_pos has 3 rows, time has 41",
    ),
}


def _episode(path):
    with np.load(path.parents[1] / "episodes" / f"{HOLD}.npz") as z:
        return dict(z)


@pytest.mark.parametrize("case", DAMAGES)
def test_a_damaged_stored_result_is_not_reused_and_its_file_and_fault_are_named(tmp_path, finished, case):
    damage, fault = DAMAGES[case]
    out = tmp_path / "lb"
    shutil.copytree(finished, out)
    path = out / "jobs" / f"{HOLD}.json"
    damage(path)
    done, faults = lb_runner.load_done(out)
    assert done == {} and list(faults) == [HOLD]
    assert faults[HOLD].startswith(f"{path}: ") and fault.format(out=out) in faults[HOLD]
    _, evals = lb_plan.plan(TINY, out, ["hold"], ["rhombus"], 1)
    assert lb_runner.reusable([], evals, done, faults) == ({}, {HOLD: faults[HOLD]})


@pytest.mark.parametrize("case", ["mse None", "mse garbage", "mse negative", "half an episode"])
def test_resume_reruns_a_damaged_result_with_one_line_naming_it(tmp_path, finished, monkeypatch, capsys, case):
    damage, fault = DAMAGES[case]
    out = tmp_path / "lb"
    shutil.copytree(finished, out)
    path = out / "jobs" / f"{HOLD}.json"
    damage(path)
    calls = _count_calls(monkeypatch)
    assert lb.main([*RESUME, str(out)]) == 0
    err = capsys.readouterr().err
    (line,) = [x for x in err.splitlines() if x.startswith(f"rerun {HOLD}: ")]
    assert line.startswith(f"rerun {HOLD}: {path}: ") and fault.format(out=out) in line
    assert calls == [HOLD]
    assert jobs.result_fault(json.loads(path.read_text())) is None  # the rerun's result replaced it
    (row,) = json.loads((out / "leaderboard.json").read_text())["rows"]
    assert row["mse"] > 0 and row["steps"] == 40
    assert json.loads((out / "leaderboard.json").read_text())["meta"]["rerun"] == {HOLD: line.split(": ", 1)[1]}


def test_a_training_whose_result_is_damaged_is_rerun_with_its_evaluations(tmp_path):
    out = tmp_path / "lb"
    (train,), evals = lb_plan.plan(TINY, out, ["ppo"], ["heldout"], 1)
    tid = job_id(train)
    res = {"status": "ok", "job": train, "id": tid, "job_wall_time_s": 1.0, "git_revision": "abc"}
    res |= {"num_timesteps": 128, "wall_time_s": 1.0, "dir": train["dir"], "skipped_checkpoints": []}
    jobs.write_json_atomic(out / "jobs" / f"{tid}.json", res)
    assert lb_runner.load_done(out) == ({tid: json.loads(json.dumps(res))}, {})
    jobs.write_json_atomic(out / "jobs" / f"{tid}.json", {**res, "num_timesteps": "lots"})
    done, faults = lb_runner.load_done(out)
    assert faults == {tid: f"{out}/jobs/{tid}.json: num_timesteps is 'lots', not an int >= 0"}
    done["eval__ppo__heldout__s0"] = {"job": evals[0]}  # its evaluation finished ok
    reused, rerun = lb_runner.reusable([train], evals, done, faults)
    assert reused == {} and rerun == {tid: faults[tid], "eval__ppo__heldout__s0": f"its training {tid} runs again"}


@pytest.mark.parametrize(
    ("board", "fault"),
    [
        ("[]", "a JSON list, not a leaderboard record"),
        ('{"rows": ', "unreadable (JSONDecodeError"),
        ('{"meta": []}', "'rows' is not a list of records"),
        ('{"rows": [], "cells": [], "skipped": [], "failed": [], "meta": {"budget": 3}}', "meta budget is 3"),
    ],
)
def test_a_damaged_leaderboard_json_is_named_with_its_fault(tmp_path, board, fault):
    path = tmp_path / "leaderboard.json"
    path.write_text(board)
    data, why = lb_record.read_board(path)
    assert data is None and why.startswith(f"{path}: {fault}")


@pytest.mark.parametrize("case", ["[]", "wall time"])
def test_resume_over_a_damaged_leaderboard_json_says_so_and_writes_a_good_one(
    tmp_path, finished, monkeypatch, capsys, case
):
    out = tmp_path / "lb"
    shutil.copytree(finished, out)
    path = out / "leaderboard.json"
    if case == "[]":
        path.write_text("[]")
        fault = "a JSON list, not a leaderboard record"
    else:
        data = json.loads(path.read_text())
        data["meta"]["wall_time_s"] = "long"
        path.write_text(json.dumps(data))
        fault = "meta wall_time_s is 'long'"
    calls = _count_calls(monkeypatch)
    assert lb.main([*RESUME, str(out)]) == 0
    assert calls == []  # the job results are fine: reused
    err = capsys.readouterr().err
    assert f"{path}: {fault}: its wall time and command are not carried over" in err
    data, why = lb_record.read_board(path)
    assert why is None and data["meta"]["reused"] == [HOLD] and "resumed_with" not in data["meta"]
    assert lb.main([*RESUME, str(out)]) == 0  # and the next --resume reads it
    assert json.loads(path.read_text())["meta"]["resumed_with"]


def test_a_job_whose_result_is_not_valid_fails_instead_of_finishing_ok(monkeypatch):
    monkeypatch.setattr(jobs, "_evaluate", lambda job: {"mse": float("nan"), "steps": 40})
    res = jobs.run_job({"kind": "eval", "agent": "hold", "task": "rhombus", "seed": 0})
    assert res["status"] == "error"
    assert res["reason"] == "ValueError: the job's result is invalid: mse is nan, not a finite number >= 0"


# ---------------------------------------------------------------------------- --workers
def test_workers_are_capped_at_the_cpus_and_the_jobs(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert lb_runner.cap_workers(2, 10) == (2, None)
    assert lb_runner.cap_workers(1000, 10) == (
        2,
        "--workers 1000 capped to 2: 2 CPU(s) here, at most 10 job(s) to run at once",
    )
    assert lb_runner.cap_workers(2, 1)[0] == 1 and lb_runner.cap_workers(1, 0) == (1, None)


def test_workers_1000_starts_no_more_workers_than_cpus_and_jobs(tmp_path, monkeypatch, capsys):
    started = []
    real = lb_runner._executor
    monkeypatch.setattr(
        lb_runner, "_executor", lambda backend, workers, addr: started.append(workers) or real(backend, 1, addr)
    )
    base = ["--budget", "tiny", "--agents", "hold", "ik-pi", "--tasks", "heldout", "--out", str(tmp_path / "lb")]
    assert lb.main([*base, "--workers", "1000"]) == 0
    cap = min(2, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count())
    assert started == [cap]
    assert f"--workers 1000 capped to {cap}: " in capsys.readouterr().err
    for bad in ("0", "-3"):
        with pytest.raises(SystemExit) as exit_:
            lb.main([*base, "--workers", bad])
        assert exit_.value.code == 2 and f"--workers must be >= 1, got {bad}" in capsys.readouterr().err


# ---------------------------------------------------------------------------- foreign files in --out
def test_a_fresh_run_deletes_only_what_the_leaderboard_wrote(tmp_path):
    out = tmp_path / "lb"
    notes, plot = out / "jobs" / "notes.txt", out / "figures" / "plot.png"
    mine = out / "jobs" / "eval__mine.json"  # named like a result, not one
    models = out / "models" / "mine"
    for d in (notes.parent, plot.parent, models):
        d.mkdir(parents=True)
    notes.write_text("my notes")
    plot.write_bytes(b"my plot")
    mine.write_text('{"x": 1}')
    lb_runner.run(TINY, out, agents=["hold"], tasks=["circle"], quiet=True)
    assert (out / "figures" / "hold_circle.png").exists() and (out / "jobs" / "eval__hold__circle__s0.json").exists()
    lb_runner.run(TINY, out, agents=["hold"], tasks=["heldout"], quiet=True)
    assert notes.read_text() == "my notes" and plot.read_bytes() == b"my plot" and mine.exists() and models.is_dir()
    assert not (out / "figures" / "hold_circle.png").exists()  # the earlier run's figure
    assert not (out / "jobs" / "eval__hold__circle__s0.json").exists()  # and its result
    assert (out / "figures" / "all_heldout.png").exists()


def test_publish_replaces_only_the_leaderboard_figures_in_docs(tmp_path):
    out, docs = tmp_path / "lb", tmp_path / "docs"
    lb_runner.run(TINY, out, agents=["hold"], tasks=["heldout"], quiet=True)
    target = docs / "leaderboard"
    target.mkdir(parents=True)
    (target / "plot.png").write_bytes(b"mine")
    (target / "hold_rhombus.png").write_bytes(b"an earlier publish")  # no manifest: known by its name
    lb_publish.publish(out, docs)
    names = {p.name for p in target.iterdir()}
    assert names == {
        ".leaderboard-figures.json",
        "all_heldout.png",
        "learning_curves.png",
        "leaderboard.json",
        "plot.png",
    }
    assert (docs / "leaderboard.md").exists()


# ---------------------------------------------------------------------------- one run per --out
def test_a_second_run_into_a_locked_out_stops_at_once_deleting_nothing(tmp_path, capsys):
    import fcntl

    out = tmp_path / "lb"
    lb_runner.run(TINY, out, agents=["hold"], tasks=["heldout"], quiet=True)
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    with open(out / lb_runner.LOCK_NAME, "a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.truncate(0)
        held.write("4242\n")
        held.flush()
        with pytest.raises(SystemExit) as exit_:
            lb.main(["--budget", "tiny", "--agents", "hold", "--tasks", "heldout", "--out", str(out)])
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert f"{out} is in use by another leaderboard run (pid 4242" in err
        assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    # released: the next run goes ahead and writes its own pid
    lb_runner.run(TINY, out, agents=["hold"], tasks=["heldout"], quiet=True)
    assert (out / lb_runner.LOCK_NAME).read_text().strip() == str(os.getpid())


# ---------------------------------------------------------------------------- exit status
def test_exit_status_is_1_when_a_job_fails_with_the_failed_jobs_on_stderr(tmp_path, break_agent, monkeypatch, capsys):
    break_agent("ik-pi", "boom\nsecond line")
    args = ["--budget", "tiny", "--tasks", "heldout", "--workers", "1"]
    assert lb.main([*args, "--agents", "hold", "ik-pi", "--out", str(tmp_path / "a")]) == 1
    err = capsys.readouterr().err
    assert "1 job(s) did not finish ok" in err
    assert "eval__ik-pi__heldout__s0: error: RuntimeError: boom" in err and "second line" not in err
    data = json.loads((tmp_path / "a" / "leaderboard.json").read_text())
    assert [f["id"] for f in data["failed"]] == ["eval__ik-pi__heldout__s0"]

    def no_training(job):
        raise RuntimeError("cannot train")

    monkeypatch.setattr(jobs, "_train", no_training)
    assert lb.main([*args, "--agents", "sac", "--out", str(tmp_path / "b")]) == 1
    err = capsys.readouterr().err
    assert "train__sac__CDRA-Track-v0__s0: error: RuntimeError: cannot train" in err
    assert "eval__sac__heldout__s0: skipped: training failed" in err

    assert lb.main([*args, "--agents", "hold", "--out", str(tmp_path / "c")]) == 0
    assert "did not finish ok" not in capsys.readouterr().err


# ---------------------------------------------------------------------------- unusable --out
def test_out_that_is_a_file_is_a_clear_error(tmp_path, capsys):
    path = tmp_path / "file"
    path.write_text("not a dir")
    base = ["--budget", "tiny", "--agents", "hold", "--tasks", "heldout", "--out"]
    with pytest.raises(SystemExit) as exit_:
        lb.main([*base, str(path)])
    assert exit_.value.code == 2
    assert f"--out {path} is a file, not a directory" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        lb.main([*base, str(path / "below")])
    assert exit_.value.code == 2 and "cannot create the directory" in capsys.readouterr().err
    assert path.read_text() == "not a dir"


def test_read_only_out_is_a_clear_error(tmp_path):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o500)
    cmd = [sys.executable, "-m", "benchmarks.leaderboard", "--budget", "tiny", "--agents", "hold", "--out", str(out)]
    if os.geteuid() == 0:  # root writes into read-only dirs unless it drops CAP_DAC_OVERRIDE
        if shutil.which("setpriv") is None:
            pytest.skip("running as root, which ignores permission bits, and no setpriv to drop that capability")
        cmd = ["setpriv", "--bounding-set", "-dac_override,-dac_read_search", *cmd]
    try:
        proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    finally:
        out.chmod(0o700)
    if proc.stderr.startswith("setpriv:"):
        pytest.skip(f"running as root, which ignores permission bits, and setpriv failed: {proc.stderr.strip()}")
    assert proc.returncode == 2, proc.stderr
    assert f"--out {out} is not writable" in proc.stderr
    assert list(out.iterdir()) == []


# ---------------------------------------------------------------------------- killed runs
def _children(pid: int) -> list[int]:
    """Pids of the live processes whose parent is ``pid`` (from /proc/*/stat)."""
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, ppid = stat.read_text().rsplit(")", 1)[1].split()[:2]
        except (OSError, ValueError):
            continue
        if int(ppid) == pid and state != "Z":
            kids.append(int(stat.parent.name))
    return kids


def _is_pool_worker(pid: int) -> bool:
    try:
        return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def _alive(pid: int) -> bool:
    """Running (a zombie, exited but not yet reaped by its new parent, counts as gone)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the pool workers in /proc")
def test_pool_workers_end_when_the_leaderboard_is_killed(tmp_path):
    out = tmp_path / "lb"
    agents = ["sac", "td3", "ppo", "sac:task", "td3:task"]  # 5 trainings: ~20 s on 2 workers
    cmd = [sys.executable, "-m", "benchmarks.leaderboard", "--budget", "tiny", "--agents", *agents]
    cmd += ["--tasks", "rhombus", "heldout", "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
            workers = [p for p in _children(proc.pid) if _is_pool_worker(p)]
            time.sleep(0.1)
        assert len(workers) == 2, f"expected 2 pool workers, found {workers}"
        time.sleep(2.0)  # into their training jobs
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [w for w in workers if _alive(w)], "pool workers outlived the killed leaderboard"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for w in workers:  # what the test started, should the fix fail
            if _alive(w) and _is_pool_worker(w):
                os.kill(w, signal.SIGKILL)
    with lb_runner.lock_out(out):  # the killed run's lock went with it
        pass


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="watches the processes in /proc")
def test_the_portable_parent_watch_ends_a_worker_whose_parent_is_killed():
    child = "import os, sys; from benchmarks.jobs import _watch_parent; print(os.getpid(), flush=True); _watch_parent(os.getppid())"
    parent = f"import subprocess, sys, time; subprocess.Popen([sys.executable, '-c', {child!r}]); time.sleep(120)"
    proc = subprocess.Popen([sys.executable, "-c", parent], cwd=REPO, stdout=subprocess.PIPE, text=True)
    worker = None
    try:
        worker = int(proc.stdout.readline())  # it runs the watch now (no PR_SET_PDEATHSIG here)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 5
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(worker)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if worker is not None and _alive(worker):
            os.kill(worker, signal.SIGKILL)
    with pytest.raises(subprocess.CalledProcessError) as exc:  # started after its parent died: ends at once
        subprocess.run(
            [sys.executable, "-c", "from benchmarks.jobs import die_with_parent; die_with_parent(-1)"],
            cwd=REPO,
            check=True,
            timeout=60,
        )
    assert exc.value.returncode == 1
