"""The RL track: one MDP for every algorithm, in rl-zoo's own recipe files, trained on the batched
plant, and a leaderboard training that an interruption does not change."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import cdra_gym
from agents.rl.common import ALGOS, load_config, load_recipe, make_train_env, recipe_file
from benchmarks import leaderboard_plan as lb_plan
from benchmarks.jobs import ATTEMPT, run_job
from cdra_gym.envs.cdra_env import observation_layout
from cdra_gym.wrappers import TrackingErrorGain, wrapper_class

REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------- the wrapper
def test_the_error_gain_scales_the_error_and_preview_only_for_one_observation_or_a_batch():
    env = gym.make("CDRA-Rhombus-v0", preview_length=3)
    wrapped = TrackingErrorGain(env, gain=20.0)
    obs, _ = env.reset(seed=0)
    layout = observation_layout(3)
    scaled = slice(layout["error"].start, layout["preview"].stop)
    out = wrapped.observation(obs)
    np.testing.assert_array_equal(out[scaled], np.float32(20.0) * obs[scaled])
    keep = np.ones(obs.shape, bool)
    keep[scaled] = False
    np.testing.assert_array_equal(out[keep], obs[keep])
    batch = np.stack([obs, 2 * obs])
    np.testing.assert_array_equal(wrapped.observation(batch), np.stack([out, wrapped.observation(2 * obs)]))
    assert wrapped.observation_space.contains(out)
    np.testing.assert_array_equal(wrapped.observation_space.high[scaled], 20.0 * env.observation_space.high[scaled])
    for bad in (0.0, -1.0, float("nan"), float("inf"), True, "20"):
        with pytest.raises(ValueError, match="gain"):
            TrackingErrorGain(env, gain=bad)
    with pytest.raises(ValueError, match="CDRA env"):
        TrackingErrorGain(gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="may name"):
        wrapper_class("gymnasium.wrappers.TimeLimit")


# ---------------------------------------------------------------------------- the recipes
def _train_env_ids() -> set[str]:
    ids = set()
    for budget in ("smoke", "quick", "full"):
        b = lb_plan.BUDGETS[budget]
        train, _ = lb_plan.plan(b, Path("/nonexistent"), list(b.agents), list(lb_plan.TASKS), 1)
        ids |= {j["env_id"] for j in train}
    return ids


def test_every_algorithm_learns_the_same_mdp_on_every_env_the_leaderboard_trains_on():
    trained = _train_env_ids()
    assert {"CDRA-Track-v0", "CDRA-Track-Randomized-v0", "CDRA-Rhombus-v0", "CDRA-Circle-v0"} <= trained
    for env_id in cdra_gym.ENV_IDS:
        mdps = {algo: load_config(algo, env_id).mdp() for algo in ALGOS}
        assert all(m == mdps["sac"] for m in mdps.values()), (env_id, mdps)
        cfg = load_config("sac", env_id)
        assert cfg.transform is None and cfg.env_kwargs["action_mode"] == "acceleration"
        assert [w for w, _ in cfg.wrappers] == ["cdra_gym.wrappers.TrackingErrorGain"]
        for algo in ALGOS:
            assert load_recipe(algo, env_id).n_timesteps >= 1
    # the leaderboard records the MDP once per training env, and refuses recipes that disagree
    b = lb_plan.BUDGETS["quick"]
    train, _ = lb_plan.plan(b, Path("/nonexistent"), list(b.agents), ["rhombus"], 1)
    track = lb_plan.rl_track(train)
    assert set(track) == {"CDRA-Track-v0", "CDRA-Track-Randomized-v0"}
    train[0]["config"] = {**train[0]["config"], "env_kwargs": {"action_mode": "rate"}}
    with pytest.raises(ValueError, match="disagree"):
        lb_plan.rl_track(train)


def test_a_recipe_the_trainer_cannot_honour_is_refused_naming_the_key(tmp_path):
    data = yaml.safe_load(recipe_file("sac").read_text())
    for key, value, match in (
        ("normalize", True, "normalize"),
        ("policy", "CnnPolicy", "MlpPolicy"),
        ("policy_kwargs", "dict(net_arch=os.system)", "neither a literal"),
        ("policy_kwargs", 7, "mapping"),
        ("env_wrapper", [{"gymnasium.wrappers.TimeLimit": {}}], "may name"),
        ("not_a_keyword", 1, "not_a_keyword"),
    ):
        bad = {**data, "CDRA-Track-v0": {**data["CDRA-Track-v0"], key: value}}
        path = tmp_path / "sac.yml"
        path.write_text(yaml.safe_dump(bad))
        with pytest.raises(ValueError, match=match):
            load_config("sac", "CDRA-Track-v0", path)


@pytest.mark.parametrize("algo", ALGOS)
def test_rl_zoo_trains_each_recipe_and_reads_what_the_project_trainer_reads(algo, tmp_path):
    """`python -m rl_zoo3.train --algo ALGO --env ID --gym-packages cdra_gym -conf agents/rl/hyperparams/ALGO.yml`
    on a tiny -n: it trains, and the hyperparameters it resolved are the project trainer's."""
    tiny = {
        "ppo": ["n_steps:16", "batch_size:32", "n_epochs:1"],
        "sac": ["learning_starts:50"],
        "td3": ["learning_starts:50"],
    }
    cmd = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", "CDRA-Track-v0", "--gym-packages", "cdra_gym",
        "-conf", str(recipe_file(algo)), "-n", "256", "--log-folder", str(tmp_path), "--eval-freq", "-1",
        "--n-eval-envs", "1", "--seed", "0", "-params", *tiny[algo],
    ]  # fmt: skip
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    run = tmp_path / algo / "CDRA-Track-v0_1"
    assert (run / "CDRA-Track-v0.zip").is_file()
    zoo = dict(yaml.load((run / "CDRA-Track-v0" / "config.yml").read_text(), Loader=yaml.UnsafeLoader))
    cfg = load_config(algo, "CDRA-Track-v0")
    assert zoo.pop("env_kwargs") == cfg.env_kwargs
    assert [next(iter(w.items())) for w in zoo.pop("env_wrapper")] == [(p, kw) for p, kw in cfg.wrappers]
    assert zoo.pop("n_envs") == cfg.n_envs and zoo.pop("policy") == "MlpPolicy"
    zoo.pop("n_timesteps")
    ours = dict(cfg.hyperparams)
    if "action_noise_std" in ours:
        assert (zoo.pop("noise_type"), zoo.pop("noise_std")) == ("normal", ours.pop("action_noise_std"))
    zoo_pk, our_pk = zoo.pop("policy_kwargs"), ours.pop("policy_kwargs")
    assert {k: v for k, v in zoo_pk.items() if k != "use_sde"} == our_pk
    for key in [p.split(":")[0] for p in tiny[algo]]:
        zoo.pop(key), ours.pop(key)
    assert zoo == ours


def test_the_batched_training_env_is_the_recipe_mdp_bit_for_bit(tmp_path):
    """make_train_env (the batched plant inside the recipe's wrappers) gives arm i what SB3's
    make_vec_env of the wrapped registered env gives env i, through autoresets."""
    from stable_baselines3.common.env_util import make_vec_env

    cfg = load_config("sac", "CDRA-Track-v0", tiny_recipe(tmp_path))
    fast = make_train_env(cfg, seed=5)
    slow = make_vec_env(cfg.env_id, n_envs=cfg.n_envs, seed=5, env_kwargs=cfg.env_kwargs, wrapper_class=cfg.wrap)
    assert fast.observation_space == slow.observation_space
    np.testing.assert_array_equal(fast.reset(), slow.reset())
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(120):  # 0.25 s references: an autoreset every 50 steps
        action = rng.uniform(-1, 1, (cfg.n_envs, 3)).astype(np.float32)
        a, b = fast.step(action), slow.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(a[2], b[2])
        for ia, ib in zip(a[3], b[3], strict=True):
            if "terminal_observation" in ib:
                resets += 1
                np.testing.assert_array_equal(ia["terminal_observation"], ib["terminal_observation"])
    assert resets == 2 * cfg.n_envs


def tiny_recipe(tmp: Path) -> Path:
    from tests.conftest import tiny_recipe_file

    return tiny_recipe_file(tmp, "sac")


# ---------------------------------------------------------------------------- resume
def test_an_interrupted_leaderboard_training_is_retrained_to_the_same_policy_and_recorded(tmp_path):
    """A train job whose dir holds an interrupted attempt discards it and trains again from scratch:
    the policy scores exactly as an uninterrupted run's, the attempt is recorded, its wall time counted."""
    budget = lb_plan.BUDGETS["tiny"]
    scores = {}
    for name in ("clean", "interrupted"):
        out = tmp_path / name
        train, evals = lb_plan.plan(budget, out, ["sac"], ["rhombus"], 1)
        (job,) = train
        if name == "interrupted":
            model_dir = Path(job["dir"])
            model_dir.mkdir(parents=True)
            (model_dir / "leaderboard_job.json").write_text(json.dumps(job))
            (model_dir / "checkpoints").mkdir()
            (model_dir / "checkpoints" / "rl_model_100_steps.zip").write_bytes(b"half a model")
            (model_dir / ATTEMPT).write_text(json.dumps({"steps": 100, "wall_time_s": 7.5, "restarts": []}))
        res = run_job(job)
        assert res["status"] == "ok", res.get("reason")
        assert not (Path(job["dir"]) / ATTEMPT).exists()
        (ev,) = evals
        scores[name] = (run_job(ev), res)
    clean, interrupted = scores["clean"], scores["interrupted"]
    assert clean[1]["restarts"] == [] and interrupted[1]["restarts"] == [{"steps": 100, "wall_time_s": 7.5}]
    assert interrupted[1]["wall_time_s"] >= 7.5
    assert interrupted[0]["mse"] == clean[0]["mse"] and interrupted[0]["rmse_mm"] == clean[0]["rmse_mm"]
    assert interrupted[0]["training_wall_time_s"] >= 7.5


# ---------------------------------------------------------------------------- tuning
def test_a_tuned_trial_is_written_into_the_recipe_block_every_env_of_the_file_shares(tmp_path):
    from agents.rl.tune import write_recipe

    path = tmp_path / "ppo.yml"
    path.write_text(recipe_file("ppo").read_text())
    tuned = {
        "learning_rate": 0.00123,
        "gamma": 0.987,
        "policy_kwargs": {"net_arch": {"pi": [64], "vf": [64]}, "activation_fn": "nn.ReLU"},
    }
    write_recipe("ppo", tuned, path)
    for env_id in ("CDRA-Track-v0", "CDRA-Rhombus-Randomized-v0"):
        cfg = load_config("ppo", env_id, path)
        assert cfg.hyperparams["learning_rate"] == 0.00123 and cfg.hyperparams["gamma"] == 0.987
        assert cfg.hyperparams["policy_kwargs"] == {"net_arch": {"pi": [64], "vf": [64]}, "activation_fn": "relu"}
        assert cfg.hyperparams["n_epochs"] == load_config("ppo", env_id).hyperparams["n_epochs"]  # the rest kept
        assert cfg.mdp() == load_config("ppo", env_id).mdp()  # tuning never touches the MDP
    assert "# PPO recipes of the RL track" in path.read_text()  # the file's comments outside the block kept
    text = yaml.safe_load(path.read_text())["_ppo"]["policy_kwargs"]
    assert text == "dict(net_arch={'pi': [64], 'vf': [64]}, activation_fn=nn.ReLU)"  # rl-zoo's own string form


# ---------------------------------------------------------------------------- rl-zoo models on the board
def test_a_model_rl_zoo_trained_on_a_recipe_is_scored_inside_the_recipe_wrappers(tmp_path):
    """An rl-zoo run directory is an agent (agents.make and the leaderboard's --agents): it acts in the
    recipe's action mode on the observation inside the recipe's wrappers, exactly as a hand-written
    loop over the same model does."""
    from stable_baselines3 import SAC

    import agents
    from benchmarks.jobs import load_outside, outside_kind
    from cdra_gym.evaluation import evaluate

    cmd = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", "sac", "--env", "CDRA-Track-v0", "--gym-packages",
        "cdra_gym", "-conf", str(recipe_file("sac")), "-n", "192", "--log-folder", str(tmp_path), "--eval-freq",
        "-1", "--seed", "3", "-params", "learning_starts:80",
    ]  # fmt: skip
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    run = tmp_path / "sac" / "CDRA-Track-v0_1"
    agent = agents.make("sac", path=run)
    assert agent.action_kwargs == {"action_mode": "acceleration", "accel_limit": 20.0}
    assert agent.training_steps == 192  # 3 steps of the recipe's 64 envs
    score = evaluate(agent, "CDRA-Rhombus-v0", max_steps=60)

    model = SAC.load(run / "CDRA-Track-v0.zip", device="cpu")
    env = TrackingErrorGain(gym.make("CDRA-Rhombus-v0", action_mode="acceleration"), gain=20.0)
    obs, info = env.reset(seed=0)
    errors = []
    for _ in range(60):
        action, _ = model.predict(obs, deterministic=True)
        obs, _, _, _, info = env.step(action)
        errors.append(info["ref_pos"] - info["ee_pos"])
    assert score["mse"] == pytest.approx(float(np.mean(np.square(errors))), rel=1e-12)

    assert outside_kind(str(run)) == "zoo"
    assert load_outside(str(run)).action_kwargs == agent.action_kwargs
    bad = run / "CDRA-Track-v0" / "config.yml"
    bad.write_text(bad.read_text().replace("  - - n_envs", "  - - normalize\n    - true\n  - - n_envs"))
    with pytest.raises(ValueError, match="normalize"):
        agents.make("sac", path=run)


def test_the_validation_section_groups_runs_by_recipe_and_amplitude(tmp_path):
    from benchmarks.reports.rl_tuning import render_validation

    def row(seed, validation_amplitude, mse, **env):
        return {"run": f"runs/{seed}", "algo": "sac", "env_id": "CDRA-Track-v0", "amplitude": validation_amplitude,
                "episodes": 8, "duration": 20.0, "mse": mse, "time_at_slip_s": 1.0, "training_steps": 400000,
                "training_seed": seed, "training_env_id": "CDRA-Track-v0", "training_env_kwargs": env,
                "training_hyperparams": {"policy_kwargs": {"net_arch": [64, 64]}}}  # fmt: skip

    path = tmp_path / "validation.jsonl"
    assert render_validation(path) == ""  # nothing stored: no section
    rows = [row(1, 1.0, 3e-3, amplitude=1.0), row(0, 1.0, 1e-3, amplitude=1.0), row(0, 1.2, 5e-3, amplitude=1.0),
            row(0, 1.0, 7e-3, amplitude=1.2, slip_weight=1.0)]  # fmt: skip
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    cells = [line for line in render_validation(path).splitlines() if line.startswith("| sac on")]
    assert len(cells) == 3
    two_seeds = next(c for c in cells if "slip_weight" not in c and " | 1 | " in c)
    assert " | 2 | 0.002 | 0.001 to 0.003 | 0: 0.001, 1: 0.003 | 1.00 |" in two_seeds
    assert sum("slip_weight=1.0" in c for c in cells) == 1
    off = row(0, 1.0, 2e-3, amplitude=1.0)
    off["training_hyperparams"]["gradient_steps"] = 4  # the track's sac recipe takes 8 on CDRA-Track-v0
    path.write_text("".join(json.dumps(r) + "\n" for r in [*rows, off]))
    cells = [line for line in render_validation(path).splitlines() if line.startswith("| sac on")]
    assert len(cells) == 4 and sum("; gradient_steps=4 (recipe 8) |" in c for c in cells) == 1


def test_a_validated_run_is_paired_with_the_board_run_of_its_training_revision():
    from benchmarks.reports.rl_tuning import render_prediction

    kwargs = {"amplitude": 1.0}

    def val(seed, mse, revision=None):
        r = {"run": f"runs/{seed}", "algo": "sac", "amplitude": None, "episodes": 32, "duration": 20.0, "mse": mse,
             "training_seed": seed, "training_env_id": "CDRA-Track-v0", "training_env_kwargs": kwargs}  # fmt: skip
        return r if revision is None else {**r, "training_git_revision": revision}

    def board(seed, mse, revision):
        return {"agent": "sac", "algo": "sac", "task": "rhombus", "seed": seed, "mse": mse, "budget": "quick",
                "training_env_id": "CDRA-Track-v0", "training_env_kwargs": kwargs, "board_git_revision": revision,
                "board_date": "d"}  # fmt: skip

    def n_runs(rows, boards):
        table = [line for line in render_prediction(rows, boards) if line.startswith("| shapes")]
        return int(table[0].split(" | ")[3]) if table else 0

    # the same recipe and seeds trained on two boards, the second ranking the runs the other way round
    boards = [board(s, m, "aaa") for s, m in enumerate([1e-4, 2e-4, 3e-4])]
    boards += [board(s, m, "bbb") for s, m in enumerate([3e-4, 2e-4, 1e-4])]
    rows = [val(s, m, "aaa") for s, m in enumerate([1e-3, 2e-3, 3e-3])]
    lines = render_prediction(rows, boards)
    assert n_runs(rows, boards) == 3 and any("| shapes |" in x and "| 1.00 |" in x for x in lines)
    rows = [val(s, m, "bbb") for s, m in enumerate([1e-3, 2e-3, 3e-3])]
    assert any("| shapes |" in x and "| -1.00 |" in x for x in render_prediction(rows, boards))
    # a row without its revision pairs only where a single board ran that recipe and seed
    assert n_runs([val(s, 1e-3 * (s + 1)) for s in range(3)], boards) == 0
    assert n_runs([val(s, 1e-3 * (s + 1)) for s in range(3)], boards[:3]) == 3
    assert n_runs([val(s, 1e-3, "ccc") for s in range(3)], boards) == 0
