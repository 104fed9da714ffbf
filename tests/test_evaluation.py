"""cdra_gym.evaluation: the leaderboard's protocol in the package, usable from outside the repository."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from cdra_gym.evaluation import (
    METRIC_KEYS,
    SUITES,
    TASKS,
    as_agent,
    evaluate,
    evaluate_suite,
    evaluate_task,
    run_task,
)

REPO = Path(__file__).resolve().parents[1]
PUBLISHED = REPO / "docs" / "leaderboard" / "leaderboard.json"


def _outside_env() -> dict[str, str]:
    """The environment of a user's shell: no PYTHONPATH pointing into the repository."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    return env


def test_a_held_policy_scores_the_published_hold_row_exactly_from_outside_the_repository(tmp_path):
    """From a directory outside the checkout, with no path into it, ``evaluate`` of a callable that
    holds the pulleys gives the published board's ``hold`` rhombus row: every metric key, every
    figure but the timings equal to the last bit, and neither ``agents`` nor ``benchmarks`` imported."""
    published = json.loads(PUBLISHED.read_text())
    row = next(r for r in published["rows"] if r["agent"] == "hold" and r["task"] == "rhombus")
    script = textwrap.dedent(
        """
        import json, sys
        import numpy as np
        from cdra_gym.evaluation import evaluate
        scores = evaluate(lambda obs: np.zeros(3), "CDRA-Rhombus-v0")
        try:
            import agents  # noqa: F401
            reachable = True
        except ModuleNotFoundError:
            reachable = False
        print(json.dumps({"scores": scores, "loaded": sorted(m for m in sys.modules if m.split(".")[0] in
              ("agents", "benchmarks")), "agents_reachable": reachable}))
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", script], cwd=tmp_path, env=_outside_env(), capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["loaded"] == [] and not got["agents_reachable"]
    scores = got["scores"]
    assert set(METRIC_KEYS) <= set(scores)
    for key in METRIC_KEYS:
        if not key.startswith("ms_per_step"):
            assert scores[key] == row[key], key
    assert scores["action_mode"] == row["action_mode"] == "rate"


def test_every_kind_of_policy_is_scored_alike():
    """A callable, an agent object (reset/act) and an SB3 model (predict) that hold the pulleys give
    the same figures; anything else is a TypeError naming what a policy may be."""
    from stable_baselines3 import PPO

    from agents.classical import HoldAgent

    class Held(PPO):
        def predict(self, obs, state=None, episode_start=None, deterministic=False):
            return np.zeros(3), state

    model = Held("MlpPolicy", gym.make("CDRA-Rhombus-v0"), n_steps=64, batch_size=64, device="cpu")
    kinds = {"callable": lambda obs: np.zeros(3), "agent": HoldAgent(), "sb3": model}
    figures = {
        name: {k: v for k, v in evaluate(p, "CDRA-Circle-v0", max_steps=30).items() if not k.startswith("ms_")}
        for name, p in kinds.items()
    }
    assert figures["callable"] == figures["agent"] == figures["sb3"]
    assert figures["callable"]["steps"] == 30
    with pytest.raises(TypeError, match="a policy is a callable"):
        as_agent(42)


def test_a_real_sb3_model_acts_deterministically_in_the_mode_it_names():
    """An SB3 model is asked for deterministic actions; an ``action_mode`` attribute on the policy
    chooses the env's mode (an RL policy trained in position mode is scored in position mode)."""
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", gym.make("CDRA-Rhombus-v0"), n_steps=64, batch_size=64, seed=0, device="cpu")
    a = evaluate(model, "CDRA-Rhombus-v0", max_steps=20)
    b = evaluate(model, "CDRA-Rhombus-v0", max_steps=20)
    assert a["mse"] == b["mse"]
    model.action_mode = "position"
    c = evaluate(model, "CDRA-Rhombus-v0", max_steps=20)
    assert c["action_mode"] == "position" and c["mse"] != a["mse"]


def test_a_task_is_scored_as_the_leaderboard_job_scores_it(tmp_path):
    """One implementation: ``evaluate_task`` of the hold agent on the held-out references of the
    tests' suite is the leaderboard job's result, figure for figure."""
    from benchmarks.jobs import run_job

    job = {
        "kind": "eval",
        "agent": "hold",
        "task": "heldout-softcable",
        "seed": 0,
        "heldout_seeds": list(SUITES["tiny"].heldout_seeds),
        "heldout_duration": SUITES["tiny"].heldout_duration,
        "max_steps": SUITES["tiny"].max_steps,
    }
    res = run_job(job)
    assert res["status"] == "ok", res.get("reason")
    mine, episodes = run_task(lambda obs: np.zeros(3), "heldout-softcable", suite="tiny")
    assert len(episodes) == len(SUITES["tiny"].heldout_seeds)
    for key in METRIC_KEYS:
        if not key.startswith("ms_per_step"):
            assert mine[key] == res[key], key
    assert [r["mse"] for r in mine["per_reference"]] == [r["mse"] for r in res["per_reference"]]


def test_a_suite_gives_a_row_of_the_board():
    row = evaluate_suite(lambda obs: np.zeros(3), suite="tiny", tasks=["rhombus", "heldout-randomized"])
    assert list(row) == ["rhombus", "heldout-randomized"]
    assert all(set(METRIC_KEYS) <= set(v) for v in row.values())
    assert row["rhombus"]["steps"] == SUITES["tiny"].max_steps
    assert len(TASKS) == 12


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (lambda p: evaluate_task(p, "square"), ValueError, "unknown task 'square'"),
        (lambda p: evaluate_task(p, "rhombus", suite="huge"), ValueError, "unknown suite 'huge'"),
        (lambda p: evaluate(p, "CDRA-Rhombus-v0", episodes=0), ValueError, "episodes must be an int >= 1"),
        (lambda p: evaluate(p, "CDRA-Rhombus-v0", max_steps=0), ValueError, "max_steps must be None"),
        (lambda p: evaluate(p, "CDRA-Rhombus-v0", seed=-1), ValueError, "seed must be an int >= 0"),
        (lambda p: evaluate(p, "CDRA-Track-v0", references=[]), ValueError, "references is empty"),
        (lambda p: evaluate_suite(p, tasks=["rhombus", "nope"]), ValueError, r"unknown tasks \['nope'\]"),
    ],
)
def test_bad_arguments_are_refused_before_any_episode(call, error, match):
    with pytest.raises(error, match=match):
        call(lambda obs: np.zeros(3))


@pytest.mark.slow
def test_a_wheel_installed_into_a_fresh_environment_scores_a_policy(tmp_path):
    """The wheel alone (built from the checkout, installed into a new virtual environment that sees
    this machine's packages but not the repository) carries the protocol."""
    import shutil

    source, wheels = tmp_path / "source", tmp_path / "wheels"  # a copy: a build writes build/ beside its source
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(".git", "runs", "build", "*.egg-info", "__pycache__"))
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
            str(source),
        ],
        check=True,
        timeout=600,
    )
    (wheel,) = wheels.glob("cdra_gym-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True, timeout=600)
    py = venv / "bin" / "python"
    subprocess.run([py, "-m", "pip", "install", "--no-deps", "-q", str(wheel)], check=True, timeout=600)
    script = (
        "import numpy as np, cdra_gym; from cdra_gym.evaluation import evaluate;"
        "print(cdra_gym.__file__); print(evaluate(lambda o: np.zeros(3), 'CDRA-Rhombus-v0', max_steps=25)['steps'])"
    )
    out = subprocess.run([py, "-c", script], cwd=tmp_path, env=_outside_env(), capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    where, steps = out.stdout.split()[-2:]
    assert str(venv) in where and steps == "25"


def test_the_readme_scores_a_policy_in_five_lines():
    """The README's snippet runs as written (on the tests' suite, to stay short)."""
    readme = (REPO / "README.md").read_text()
    (block,) = [b for b in readme.split("```python\n")[1:] if "cdra_gym.evaluation" in b.split("```")[0]]
    code = block.split("```")[0]
    assert len([line for line in code.splitlines() if line.strip()]) <= 5
    assert 'suite="quick"' in code
    namespace: dict = {}
    exec(code.replace('suite="quick"', 'suite="tiny"'), namespace)  # noqa: S102
    assert namespace["policy"] is not None
