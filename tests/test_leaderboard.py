"""The leaderboard: aggregation on hand-made numbers, a tiny end-to-end run, --resume, Ray."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import benchmarks.leaderboard as lb
import benchmarks.leaderboard_plan as lb_plan
import benchmarks.leaderboard_runner as lb_runner
from benchmarks.aggregate import iqm, iqm_interval, summarize
from benchmarks.jobs import job_id, write_json_atomic


# ---------------------------------------------------------------------------- aggregation
def test_iqm_is_the_trimmed_mean_of_the_middle_half():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 100]) == pytest.approx(4.5)  # drops 1, 2 and 7, 100
    assert iqm([4, 1, 3, 2]) == pytest.approx(2.5)  # drops 1 and 4
    assert iqm([1, 2, 9]) == pytest.approx(4.0)  # n < 4: nothing dropped
    assert iqm([7.0]) == 7.0
    with pytest.raises(ValueError):
        iqm([])
    with pytest.raises(ValueError):
        iqm([1.0, math.nan])


def test_summarize_hand_made_numbers():
    s = summarize([1.0, 2.0, 3.0, 4.0])
    assert (s.n, s.mean, s.iqm) == (4, 2.5, 2.5)
    assert s.std == pytest.approx(math.sqrt(5 / 3))  # sample std, ddof=1
    assert 1.0 <= s.ci_low <= s.iqm <= s.ci_high <= 4.0
    one = summarize([0.5])
    assert one.std == 0.0 and math.isnan(one.ci_low) and math.isnan(one.ci_high)


def test_bootstrap_interval_is_seeded_and_degenerate_for_constants():
    assert iqm_interval([3.0] * 6) == (3.0, 3.0)
    x = np.random.default_rng(0).normal(size=10)
    assert iqm_interval(x, seed=1) == iqm_interval(x, seed=1)
    lo, hi = iqm_interval(x)
    assert lo < iqm(x) < hi
    wide = iqm_interval(x * 10)
    assert wide[1] - wide[0] == pytest.approx(10 * (hi - lo))
    with pytest.raises(ValueError):
        iqm_interval(x, confidence=1.5)


def test_rliable_interval_matches_a_percentile_bootstrap_by_hand():
    from scipy.stats import trim_mean

    x = np.random.default_rng(3).lognormal(size=7)
    idx = np.random.default_rng(4).integers(0, x.size, size=(20_000, x.size))
    by_hand = np.percentile([trim_mean(x[i], 0.25) for i in idx], [2.5, 97.5])
    assert iqm_interval(x, n_boot=20_000) == pytest.approx(tuple(by_hand), rel=0.03)


def test_write_json_atomic_leaves_no_temporary_files(tmp_path):
    path = tmp_path / "a" / "job.json"
    write_json_atomic(path, {"x": 1})
    write_json_atomic(path, {"x": 2})
    assert json.loads(path.read_text()) == {"x": 2}
    assert [p.name for p in path.parent.iterdir()] == ["job.json"]


# ---------------------------------------------------------------------------- planning and CLI
def test_unknown_agent_and_bad_variant_name_valid_ones(tmp_path):
    with pytest.raises(ValueError, match="valid agents: .*ik-pi"):
        lb_plan.plan(lb_plan.BUDGETS["tiny"], tmp_path, ["nope"], ["rhombus"], 1)
    with pytest.raises(ValueError, match="variant"):
        lb_plan.plan(lb_plan.BUDGETS["tiny"], tmp_path, ["ik-pi:shipped"], ["rhombus"], 1)


def test_plan_trains_once_per_algo_and_seed(tmp_path):
    train, evals = lb_plan.plan(
        lb_plan.BUDGETS["tiny"], tmp_path, ["sac", "hold", "td3:task"], ["rhombus", "heldout"], 2
    )
    ids = sorted(job_id(j) for j in train)
    assert ids == sorted(
        [f"train__sac__CDRA-Track-v0__s{s}" for s in (0, 1)] + [f"train__td3__CDRA-Rhombus-v0__s{s}" for s in (0, 1)]
    )
    # hold runs once (deterministic); sac on 2 seeds x 2 tasks; td3:task on the paper task only
    assert sum(j["agent"] == "hold" for j in evals) == 2
    assert sum(j["agent"] == "sac" for j in evals) == 4
    assert {j["task"] for j in evals if j["agent"] == "td3:task"} == {"rhombus"}


def test_help_names_every_flag(capsys):
    with pytest.raises(SystemExit) as exit_:
        lb.main(["--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    for flag in (
        "--budget",
        "--out",
        "--agents",
        "--tasks",
        "--seeds",
        "--workers",
        "--resume",
        "--backend",
        "--ray-address",
        "--publish",
        "--publish-anyway",
    ):
        assert flag in text
    assert "smoke" in text and "quick" in text and "full" in text


# ---------------------------------------------------------------------------- end to end
def test_tiny_leaderboard_end_to_end_and_resume(tmp_path, monkeypatch):
    out = tmp_path / "lb"
    agents = ["hold", "ik-pi", "sac", "td3:shipped", "nn-mpc"]
    data = lb_runner.run(lb_plan.BUDGETS["tiny"], out, agents=agents, tasks=["rhombus", "circle"], quiet=True)
    rows = data["rows"]
    keys = {"agent", "task", "seed", "mse", "rmse_mm", "max_error_mm", "ms_per_step", "training_steps"}
    assert rows and all(keys <= set(r) for r in rows)
    ran = {(r["agent"], r["task"]) for r in rows}
    assert {("hold", "rhombus"), ("ik-pi", "circle"), ("sac", "rhombus"), ("sac", "circle")} <= ran
    assert all(r["training_steps"] == 256 for r in rows if r["agent"] == "sac")
    # every job has its own result file; an agent that cannot run is reported, not dropped
    reported = {(r["agent"], r["task"]) for r in data["skipped"]} | ran
    assert reported == {(a, t) for a in agents for t in ("rhombus", "circle")}
    assert len(list((out / "jobs").glob("eval__*.json"))) == 10
    assert json.loads((out / "leaderboard.json").read_text())["rows"] == rows
    md = (out / "leaderboard.md").read_text()
    assert "Evaluation protocol" in md and "IQM" in md and "(n=1)" in md
    assert "nn-mpc" in md  # a row or a "Not run" line, never silence
    assert (out / "figures" / "ik-pi_rhombus.png").exists() and (out / "figures" / "all_circle.png").exists()
    # ik-pi beats holding still, even on 40 steps
    mse = {(r["agent"], r["task"]): r["mse"] for r in rows}
    assert mse[("ik-pi", "circle")] < mse[("hold", "circle")]

    calls = []
    real = lb_runner.run_job
    monkeypatch.setattr(lb_runner, "run_job", lambda job: calls.append(job_id(job)) or real(job))
    again = lb_runner.run(
        lb_plan.BUDGETS["tiny"], out, agents=agents, tasks=["rhombus", "circle"], resume=True, quiet=True
    )
    done_ok = {job_id({"kind": "eval", **r}) for r in rows}
    assert not done_ok & set(calls)  # finished jobs are skipped
    assert "train__sac__CDRA-Track-v0__s0" not in calls
    assert {r["agent"] for r in again["rows"]} == {r["agent"] for r in rows}

    calls.clear()
    lb_runner.run(lb_plan.BUDGETS["tiny"], out, agents=["hold"], tasks=["circle"], quiet=True)
    assert calls == ["eval__hold__circle__s0"]  # without --resume the job runs again


@pytest.mark.slow
def test_two_tiny_jobs_on_local_ray(tmp_path):
    pytest.importorskip("ray")
    import ray

    try:
        data = lb_runner.run(
            lb_plan.BUDGETS["tiny"],
            tmp_path,
            agents=["hold", "ik-pi"],
            tasks=["circle"],
            backend="ray",
            workers=2,
            quiet=True,
        )
    finally:
        ray.shutdown()
    assert sorted(r["agent"] for r in data["rows"]) == ["hold", "ik-pi"]
    assert len(list((tmp_path / "jobs").glob("*.json"))) == 2


def test_reproduction_reads_what_exists_and_says_what_does_not(tmp_path):
    from benchmarks.reports.reproduction import NOT_YET, write_reproduction

    docs = tmp_path / "docs"
    text = write_reproduction(docs, leaderboard=None).read_text()
    assert text.count(NOT_YET) >= 8 and "2.59517e-4" not in text and "0.000259517" in text
    # the metrics.json of a tiny `python -m agents.sysid` run, as that command writes it
    sysid = json.loads((Path(__file__).parent / "data" / "sysid_metrics.json").read_text())
    (docs / "sysid").mkdir(parents=True)
    (docs / "sysid" / "metrics.json").write_text(json.dumps(sysid))
    write_json_atomic(docs / "mpc" / "rhombus-surrogate" / "metrics.json", {"mse": 2.5e-7})
    write_json_atomic(docs / "mpc" / "circle" / "metrics.json", {"mse": 3.5e-6, "plant": "physics"})
    board = {"rows": [{"agent": "ik-pi", "task": "circle", "mse": 4e-7}], "meta": {"budget": "smoke", "command": "x"}}
    text = write_reproduction(docs, leaderboard=board).read_text()
    test = sysid["static-h20-70/15/15"]["test"]
    assert f"| testing | 0.000300858 | 0.999810 | {test['mse']:.4g} | {test['r']:.8f} |" in text
    assert "Source: `docs/sysid/metrics.json`." in text
    assert "| rhombus | 0.0001 | 2.5e-07 | not yet measured | not yet measured |" in text
    assert "| circle | 4.99e-05 | not yet measured | 3.5e-06 | not yet measured | 4e-07 (`ik-pi`, n=1) |" in text


def test_the_world_variant_trains_on_each_worlds_own_references_and_shares_the_others(tmp_path):
    tasks = ["rhombus", "heldout", "rhombus-horizontal", "circle-horizontal", "heldout-softcable", "circle-randomized"]
    train, evals = lb_plan.plan(lb_plan.BUDGETS["tiny"], tmp_path, ["sac", "sac:rand", "sac:world"], tasks, 2)
    by_env = {}
    for j in train:
        by_env.setdefault(j["env_id"], []).append(j["seed"])
    # one training per world and seed: the paper world's and the Randomized world's are sac's and sac:rand's
    assert {e: sorted(s) for e, s in by_env.items()} == {
        e: [0, 1]
        for e in ("CDRA-Track-v0", "CDRA-Track-Randomized-v0", "CDRA-Track-Horizontal-v0", "CDRA-Track-SoftCable-v0")
    }
    dirs = {(j["agent"], j["task"], j["seed"]): j["model_dir"] for j in evals}
    env_of = {j["dir"]: j["env_id"] for j in train}
    for seed in (0, 1):
        assert dirs[("sac:world", "rhombus", seed)] == dirs[("sac", "rhombus", seed)]
        assert dirs[("sac:world", "circle-randomized", seed)] == dirs[("sac:rand", "circle-randomized", seed)]
        assert env_of[dirs[("sac:world", "circle-horizontal", seed)]] == "CDRA-Track-Horizontal-v0"
        assert env_of[dirs[("sac:world", "heldout-softcable", seed)]] == "CDRA-Track-SoftCable-v0"
    assert "sac:world" in lb_plan.BUDGETS["standard"].agents


def test_harder_worlds_run_as_tasks_with_safety_figures(tmp_path):
    from cdra_gym.evaluation import task_env_id

    assert task_env_id("circle-softcable") == "CDRA-Circle-SoftCable-v0"
    assert task_env_id("heldout-randomized") == "CDRA-Track-Randomized-v0"
    assert {"rhombus-horizontal", "circle-randomized", "heldout-softcable"} <= set(lb_plan.TASKS)
    train, _ = lb_plan.plan(lb_plan.BUDGETS["tiny"], tmp_path, ["sac:rand"], ["rhombus", "heldout-horizontal"], 1)
    assert [j["env_id"] for j in train] == ["CDRA-Track-Randomized-v0"]  # one policy for every task
    tasks = ["rhombus-horizontal", "heldout-randomized"]
    data = lb_runner.run(lb_plan.BUDGETS["tiny"], tmp_path / "lb", agents=["hold", "ik-pi"], tasks=tasks, quiet=True)
    rows = {(r["agent"], r["task"]): r for r in data["rows"]}
    assert set(rows) == {(a, t) for a in ("hold", "ik-pi") for t in tasks}
    for r in rows.values():
        for key in ("time_on_stop_s", "time_slack_s", "time_at_slip_s"):
            assert 0.0 <= r[key] <= 40 * 0.005 + 1e-9  # at most the (truncated) episode
    # in the horizontal world a held arm floats in the deadband: its cables are slack
    assert rows[("hold", "rhombus-horizontal")]["time_slack_s"] > 0.1
    md = (tmp_path / "lb" / "leaderboard.md").read_text()
    assert "### In the Horizontal world" in md and "### In the Randomized world" in md
    assert "| on stop (s) | slack (s) | at slip (s) |" in md
