"""Residual RL: the env receives the base controller's action plus the policy's scaled correction,
clipped, in training (the wrapper) and in evaluation (the agent) alike; the recipes are the RL
track's MDP; the trainer, rl-zoo and the leaderboard know the residual learner."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import agents
import cdra_gym
from agents.classical import BacklashAgent
from agents.rl.common import RESIDUAL_WRAPPER, load_config, load_recipe, make_train_env, recipe_file
from agents.rl.residual import (
    BASE_ROWS,
    ResidualAction,
    ResidualAgent,
    VecResidualAction,
    correction_weight,
    residual_action,
)
from agents.rl.train import train
from benchmarks import leaderboard_plan as lb_plan
from benchmarks.jobs import run_job
from cdra_gym.evaluation import evaluate_task, run_episode
from cdra_gym.wrappers import TrackingErrorGain

REPO = Path(__file__).resolve().parents[1]
TRACK = {"action_mode": "acceleration"}


class Scripted:
    """A correction policy replaying fixed actions (then zeros), the Agent interface."""

    def __init__(self, actions: np.ndarray) -> None:
        self.actions = np.asarray(actions, dtype=np.float32)

    def reset(self, env: gym.Env) -> None:
        self._t = 0

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        a = self.actions[self._t] if self._t < len(self.actions) else np.zeros(3, np.float32)
        self._t += 1
        return a


class Recorded(gym.Wrapper):
    """Records what the env receives, and what a second ik-bc (its own state) would have sent from
    the same observation and info at that moment (``action_for`` reads the env's state)."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.shadow = BacklashAgent()
        self.shadow.reset(self.env)
        self.last, self.actions, self.base, self.errors = (obs, info), [], [], []
        return obs, info

    def step(self, action):
        self.base.append(self.shadow.act(*self.last))
        self.errors.append(self.last[1]["tracking_error"])
        self.actions.append(np.array(action))
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.last = (obs, info)
        return obs, reward, terminated, truncated, info


def _corrections(n: int) -> np.ndarray:
    """Corrections beyond [-1, 1] too, and runs at +-1 that push the sum past the action bounds."""
    rng = np.random.default_rng(3)
    c = rng.uniform(-1.6, 1.6, (n, 3))
    c[20:40] = 1.0
    c[60:80] = -1.0
    return c.astype(np.float32)


# ---------------------------------------------------------------------------- one combined action
def test_the_env_receives_base_plus_scaled_correction_clipped_in_the_wrapper_and_the_agent_alike():
    n, scale = 120, 0.6
    corrections = _corrections(n)
    inner = Recorded(gym.make("CDRA-Rhombus-Randomized-v0", **TRACK))
    wrapped = ResidualAction(inner, base="ik-bc", scale=scale)
    assert wrapped.action_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    wrapped.reset(seed=0)
    for c in corrections:
        wrapped.step(c)
    # the base on the same observations, infos and env states, and the formula by hand
    base = np.array(inner.base, np.float32)
    by_hand = np.clip(base + np.float32(scale) * np.clip(corrections, -1, 1), -1, 1)
    got = np.array(inner.actions)
    np.testing.assert_array_equal(got, by_hand)
    assert np.any(np.abs(corrections) > 1) and np.any(np.abs(base + scale * np.clip(corrections, -1, 1)) > 1)
    assert not np.allclose(got, base)
    np.testing.assert_array_equal(residual_action(base, corrections, scale, wrapped.env.action_space), got)

    # the agent, in an evaluation from the same seed: the same actions, to the bit
    agent = ResidualAgent(Scripted(corrections), "ik-bc", scale)
    ep = run_episode(gym.make("CDRA-Rhombus-Randomized-v0", **TRACK), agent, seed=0, max_steps=n)
    np.testing.assert_array_equal(ep.actions, got)


def test_the_gate_fades_the_correction_with_the_tracking_error_in_the_wrapper_and_the_agent_alike():
    """With a gate the env receives base + scale * min(1, e / gate) * clip(c): e the tracking error
    of the info the base acts on; the agent gives the same actions; no gate is a weight of 1."""
    n, scale, gate = 150, 0.6, 0.005
    corrections = _corrections(n)
    inner = Recorded(gym.make("CDRA-Rhombus-Randomized-v0", **TRACK))
    wrapped = ResidualAction(inner, base="ik-bc", scale=scale, gate=gate)
    wrapped.reset(seed=0)
    for c in corrections:
        wrapped.step(c)
    base, errors = np.array(inner.base, np.float32), np.array(inner.errors)
    weight = np.minimum(1.0, errors / gate)
    assert weight.min() < 0.5 and weight.max() == 1.0  # the episode has both: faded and whole
    by_hand = np.clip(base + (scale * weight).astype(np.float32)[:, None] * np.clip(corrections, -1, 1), -1, 1)
    got = np.array(inner.actions)
    np.testing.assert_array_equal(got, by_hand)
    agent = ResidualAgent(Scripted(corrections), "ik-bc", scale, gate=gate)
    ep = run_episode(gym.make("CDRA-Rhombus-Randomized-v0", **TRACK), agent, seed=0, max_steps=n)
    np.testing.assert_array_equal(ep.actions, got)
    assert correction_weight(0.3, None) == 1.0 and correction_weight(0.01, 0.02) == 0.5
    for bad in (0.0, -1.0, float("inf"), True, "0.05"):
        with pytest.raises(ValueError, match="gate"):
            ResidualAction(gym.make("CDRA-Rhombus-v0", **TRACK), gate=bad)


def test_the_batched_residual_env_is_the_single_envs_arm_by_arm_bit_for_bit():
    """``VecResidualAction`` over the batched plant: arm i's observations, rewards, ends and terminal
    observations are those of a ``ResidualAction`` over one env seeded seed + i, through its
    resets (each arm's base reset with its arm), with a gate, in the Randomized world."""
    from cdra_gym.envs.sb3 import CDRAVecEnv

    kw = {**TRACK, "duration": 0.4, "amplitude": 1.0, "family": "mixed"}
    n, seed, settings = 3, 5, {"base": "ik-bc", "scale": 0.3, "gate": 0.05}
    inner = CDRAVecEnv("CDRA-Track-Randomized-v0", n, seed=seed, info_keys=("tracking_error",), **kw)
    venv = VecResidualAction(inner, **settings)
    singles = [ResidualAction(gym.make("CDRA-Track-Randomized-v0", **kw), **settings) for _ in range(n)]
    np.testing.assert_array_equal(venv.reset(), np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]))
    rng, ends = np.random.default_rng(0), 0
    for _ in range(250):
        a = rng.uniform(-1.5, 1.5, (n, 3)).astype(np.float32)
        venv.step_async(a)
        obs, rewards, dones, infos = venv.step_wait()
        for i, env in enumerate(singles):
            o, r, terminated, truncated, _ = env.step(a[i])
            assert bool(dones[i]) == (terminated or truncated)
            if dones[i]:
                np.testing.assert_array_equal(infos[i]["terminal_observation"], o)
                o, _ = env.reset()
                ends += 1
            np.testing.assert_array_equal(obs[i], o)
            assert rewards[i] == np.float32(r)
    assert ends >= 6  # every arm through at least two resets
    with pytest.raises(TypeError, match="CDRAVecEnv"):
        VecResidualAction(make_train_env(load_config("sac", "CDRA-Track-v0"), seed=0))
    with pytest.raises(TypeError, match="name it"):
        VecResidualAction(inner, base=BacklashAgent())


def test_with_a_zero_correction_the_residual_agent_scores_exactly_its_base():
    base = evaluate_task(agents.make("ik-bc"), "rhombus-randomized", max_steps=300, env_kwargs=TRACK)
    for policy, scale in ((Scripted(_corrections(300)), 0.0), (Scripted(np.zeros((0, 3))), 0.1)):
        agent = ResidualAgent(policy, "ik-bc", scale)
        got = evaluate_task(agent, "rhombus-randomized", max_steps=300, env_kwargs=TRACK)
        assert (got["mse"], got["max_error_mm"], got["steps"]) == (base["mse"], base["max_error_mm"], base["steps"])
    moved = evaluate_task(ResidualAgent(Scripted(_corrections(300)), "ik-bc", 0.1), "rhombus-randomized",
                          max_steps=300, env_kwargs=TRACK)  # fmt: skip
    assert moved["mse"] != base["mse"]


def test_the_base_row_is_the_residual_agent_with_every_correction_0_in_the_tracks_mode():
    """``ik-bc-accel``, the board's row a residual learner is judged against, is the recipe's base as
    it acts under a residual policy: scored in the track's mode, bit for bit the zero correction."""
    cfg = load_config("residual-sac", "CDRA-Track-v0")
    row = agents.make(BASE_ROWS[cfg.residual["base"]])
    assert row.action_mode == cfg.env_kwargs["action_mode"] == "acceleration"
    zero = ResidualAgent(Scripted(_corrections(300)), cfg.residual["base"], 0.0)
    zero.action_mode = row.action_mode
    for task in ("rhombus", "heldout-horizontal"):
        got = evaluate_task(row, task, max_steps=300)
        want = evaluate_task(zero, task, max_steps=300)
        assert got["action_mode"] == "acceleration"
        assert (got["mse"], got["max_error_mm"], got["steps"]) == (want["mse"], want["max_error_mm"], want["steps"])
    assert agents.make("ik-bc").__dict__.get("action_mode") is None  # the ik-bc row stays in rate mode
    with pytest.raises(ValueError, match="action_mode"):
        BacklashAgent(action_mode="torque")


def test_the_page_judges_the_residual_against_nn_mpc_and_against_its_base():
    from benchmarks.reports.leaderboard import _residual_lines

    tasks = ["rhombus", "rhombus-randomized", "circle-randomized"]
    mse = {
        ("residual-sac", "rhombus"): [1e-6, 3e-6],
        ("residual-sac", "rhombus-randomized"): [1e-6],
        ("residual-sac", "circle-randomized"): [5e-6],
        ("nn-mpc", "rhombus-randomized"): [2e-3],
        ("nn-mpc", "circle-randomized"): [4e-6],
        ("ik-bc-accel", "rhombus"): [1e-6],
        ("ik-bc-accel", "rhombus-randomized"): [1e-6],
        ("ik-bc-accel", "circle-randomized"): [5e-6],
    }
    cells = {k: [{"mse": x} for x in v] for k, v in mse.items()}
    text = "\n".join(_residual_lines(cells, ["nn-mpc", "ik-bc-accel", "residual-sac"], tasks))
    assert "rhombus-randomized 1e-06 against 0.002, circle-randomized 5e-06 against 4e-06: missed" in text
    assert "worse on 1 of 3 tasks (at worst 2x its MSE, on rhombus): missed" in text
    cells[("residual-sac", "rhombus")] = [{"mse": 1e-6}]
    cells[("residual-sac", "circle-randomized")] = [{"mse": 4e-6}]
    text = "\n".join(_residual_lines(cells, ["nn-mpc", "ik-bc-accel", "residual-sac"], tasks))
    assert "circle-randomized 4e-06 against 4e-06: met" in text and "at or below it on all 3 tasks: met" in text
    assert _residual_lines(cells, ["nn-mpc", "ik-bc-accel"], tasks) == []


@pytest.mark.filterwarnings("ignore:surrogate:UserWarning")  # the shipped static map, fitted on the nominal plant
def test_any_registered_agent_is_a_base_nn_mpc_too():
    def actions(agent) -> np.ndarray:
        env = gym.make("CDRA-Circle-Randomized-v0", **TRACK)
        return run_episode(env, agent, seed=0, max_steps=30).actions

    alone = actions(agents.make("nn-mpc"))
    np.testing.assert_array_equal(actions(ResidualAgent(Scripted(np.ones((30, 3))), "nn-mpc", 0.0)), alone)
    nudged = actions(ResidualAgent(Scripted(np.ones((30, 3))), "nn-mpc", 0.05))
    assert not np.array_equal(nudged, alone)


def test_bad_settings_are_refused():
    env = gym.make("CDRA-Rhombus-v0", **TRACK)
    for bad in (-0.1, float("nan"), True, "0.1"):
        with pytest.raises(ValueError, match="scale"):
            ResidualAction(env, scale=bad)
    with pytest.raises(ValueError, match="unknown agent"):
        ResidualAction(env, base="no-such-agent")

    class RateBase(BacklashAgent):
        action_mode = "rate"

    wrapped = ResidualAction(env, base=RateBase())
    with pytest.raises(ValueError, match="acts in action_mode 'rate'"):
        wrapped.reset(seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        ResidualAction(gym.make("CDRA-Rhombus-v0", **TRACK)).step(np.zeros(3))


# ---------------------------------------------------------------------------- the recipes
def test_the_residual_recipes_are_the_tracks_mdp_and_sac_settings_with_the_residual_wrapper_first():
    assert f"{ResidualAction.__module__}.{ResidualAction.__qualname__}" == RESIDUAL_WRAPPER
    for env_id in cdra_gym.ENV_IDS:
        residual, sac = load_config("residual-sac", env_id), load_config("sac", env_id)
        assert residual.algo == "sac" and residual.residual == {"base": "ik-bc", "scale": 0.1, "gate": 0.05}
        assert residual.wrappers[0][0] == RESIDUAL_WRAPPER and residual.wrappers[1:] == sac.wrappers
        assert (residual.env_kwargs, residual.hyperparams, residual.n_envs) == (sac.env_kwargs, sac.hyperparams,
                                                                                sac.n_envs)  # fmt: skip
        assert load_recipe("residual-sac", env_id).n_timesteps == load_recipe("sac", env_id).n_timesteps
        assert sac.residual is None


def test_a_residual_recipe_out_of_order_or_missing_is_refused(tmp_path):
    data = yaml.safe_load(recipe_file("residual-sac").read_text())
    entry = data["CDRA-Track-v0"]
    entry["env_wrapper"] = entry["env_wrapper"][::-1]
    path = tmp_path / "residual-sac.yml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match="must come first"):
        load_config("residual-sac", "CDRA-Track-v0", path)
    with pytest.raises(ValueError, match="needs agents.rl.residual.ResidualAction"):
        load_config("residual-sac", "CDRA-Track-v0", recipe_file("sac"))


# ---------------------------------------------------------------------------- training
def test_a_tiny_residual_training_runs_through_the_trainer_and_is_the_registered_agent(tmp_path, tiny_hyperparams):
    recipe = tiny_hyperparams("residual-sac")
    cfg = load_config("residual-sac", "CDRA-Track-v0", recipe)
    venv = make_train_env(cfg, seed=0)
    assert isinstance(venv.venv.venv, VecResidualAction) and venv.num_envs == 2  # on the batched plant
    venv.close()
    out = tmp_path / "run"
    meta = train("residual-sac", "CDRA-Track-v0", 128, 0, out, progress_bar=False, hyperparams=recipe,
                 overrides={"learning_starts": 64, "batch_size": 32})  # fmt: skip
    assert meta["num_timesteps"] >= 128 and meta["learner"] == "residual-sac"
    assert meta["config"]["wrappers"][0] == [RESIDUAL_WRAPPER, {"base": "ik-bc", "scale": 0.1, "gate": 0.05}]

    agent = agents.make("residual-sac", path=out)
    assert isinstance(agent, ResidualAgent) and (agent.base_name, agent.scale, agent.gate) == ("ik-bc", 0.1, 0.05)
    assert agent.action_kwargs == {"action_mode": "acceleration", "accel_limit": 20.0}
    assert agent.training_steps == meta["num_timesteps"]
    # the trained correction, through the policy's observation wrappers, on top of the base
    env = gym.make("CDRA-Rhombus-v0", **agent.action_kwargs)
    obs, info = env.reset(seed=0)
    agent.reset(env)
    shadow = BacklashAgent()
    shadow.reset(env)
    correction, _ = agent.policy.model.predict(TrackingErrorGain(env, 20.0).observation(obs), deterministic=True)
    weight = correction_weight(info["tracking_error"], 0.05)
    want = residual_action(shadow.act(obs, info), correction, 0.1, env.action_space, weight)
    np.testing.assert_array_equal(agent.act(obs, info), want)

    ik_bc = evaluate_task(agents.make("ik-bc"), "rhombus", max_steps=200, env_kwargs=agent.action_kwargs)
    off = evaluate_task(agents.make("residual-sac", path=out, scale=0.0), "rhombus", max_steps=200)
    assert off["mse"] == ik_bc["mse"] and off["action_mode"] == "acceleration"
    with pytest.raises(ValueError, match="residual"):
        agents.make("sac", path=out)  # the correction alone is not a controller
    with pytest.raises(ValueError, match="not of 'nn-mpc'"):
        agents.make("residual-sac", path=out, base="nn-mpc")


def test_rl_zoo_trains_the_residual_recipe_and_its_run_is_the_residual_agent(tmp_path, tiny_hyperparams):
    """`python -m rl_zoo3.train --algo sac --env CDRA-Track-v0 --gym-packages cdra_gym -conf
    agents/rl/hyperparams/residual-sac.yml` on a tiny -n (rl-zoo imports the wrapper by its path)."""
    cmd = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", "sac", "--env", "CDRA-Track-v0", "--gym-packages", "cdra_gym",
        "-conf", str(tiny_hyperparams("residual-sac")), "-n", "64", "--log-folder", str(tmp_path / "zoo"),
        "--eval-freq", "-1", "--seed", "0", "-params", "learning_starts:32",
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    agent = agents.make("residual-sac", path=tmp_path / "zoo" / "sac" / "CDRA-Track-v0_1")
    assert isinstance(agent, ResidualAgent) and agent.base_name == "ik-bc"
    assert evaluate_task(agent, "rhombus", max_steps=40)["steps"] == 40


# ---------------------------------------------------------------------------- the leaderboard
def test_the_leaderboard_plans_residual_rows_in_every_world_and_runs_them(tmp_path):
    smoke = lb_plan.BUDGETS["smoke"]
    train_jobs, evals = lb_plan.plan(smoke, tmp_path, list(smoke.agents), list(lb_plan.TASKS), smoke.seeds)
    (job,) = [j for j in train_jobs if j["algo"] == "residual-sac"]
    assert job["env_id"] == "CDRA-Track-v0" and job["steps"] == smoke.train_steps["sac"]
    assert job["config"]["wrappers"][0][0] == RESIDUAL_WRAPPER
    assert {e["task"] for e in evals if e["agent"] == "residual-sac"} == set(lb_plan.TASKS)
    assert all(e["model_dir"] == job["dir"] for e in evals if e["agent"] == "residual-sac")
    for name in ("quick", "standard", "full"):
        assert {"residual-sac", "ik-bc-accel"} <= set(lb_plan.BUDGETS[name].agents)
    for name in ("standard", "full"):  # quick leaves the randomised plant's residual out (its hour)
        assert "residual-sac:rand" in lb_plan.BUDGETS[name].agents
    with pytest.raises(ValueError, match="no shipped checkpoint"):
        lb_plan.parse_agent("residual-sac:shipped")

    tiny = lb_plan.BUDGETS["tiny"]
    (tj,), (ev,) = lb_plan.plan(tiny, tmp_path / "tiny", ["residual-sac:rand"], ["rhombus-randomized"], 1)
    assert tj["env_id"] == "CDRA-Track-Randomized-v0"
    trained = run_job(tj)
    assert trained["status"] == "ok", trained.get("reason")
    scored = run_job(ev)
    assert scored["status"] == "ok", scored.get("reason")
    assert scored["action_mode"] == "acceleration" and scored["steps"] == tiny.max_steps
