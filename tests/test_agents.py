"""Agents: the registry, the classical baselines on the physics plant, RL training and loading."""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import agents
import cdra_gym  # noqa: F401  (registers the envs)
from agents.classical import BacklashAgent, BrakingServo, HoldAgent, IKPIAgent, follow_ik
from agents.rl.common import (
    ALGOS,
    PolicyTransform,
    TrainConfig,
    TransformWrapper,
    load_config,
    load_recipe,
)
from agents.rl.policy import CHECKPOINTS, SHIPPED_RECIPES, make_sac
from agents.rl.train import main as train_main
from agents.rl.train import train
from cdra_gym.envs.cdra_env import observation_layout
from cdra_gym.evaluation import run_episode
from cdra_gym.physics import ArmParams
from tests.conftest import tiny_recipe_file


def slow_circle(steps: int = 600, radius: float = 0.04) -> np.ndarray:
    """A slow circle (0.04 m in 3 s) inside the workspace, away from the stretched home pose."""
    theta = np.linspace(0, 2 * np.pi, steps + 1)
    return np.array([1.35, 0.1]) + radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)


def _dls_reference(q: np.ndarray, target: np.ndarray, length: float, lim: float) -> np.ndarray:
    """Damped least squares for three links of equal length, from the equations: the tip is
    sum_i L (cos phi_i, sin phi_i) past the base link, phi the cumulative joint angles."""
    q = q.astype(float).copy()
    for _ in range(50):
        phi = np.cumsum(q)
        tip = np.array([length + length * np.cos(phi).sum(), length * np.sin(phi).sum()])
        e = target - tip
        if e @ e < 1e-20:
            break
        jac = np.array(
            [[-length * np.sin(phi[j:]).sum() for j in range(3)], [length * np.cos(phi[j:]).sum() for j in range(3)]]
        )
        q = np.clip(q + jac.T @ np.linalg.solve(jac @ jac.T + 1e-3 * np.eye(2), e), -lim, lim)
    return q


def test_follow_ik_is_damped_least_squares_and_reaches_what_the_joints_can():
    """The compiled IK against the same iteration written from the equations: equal to rounding on
    targets a path step away (the way the agents call it), reached to a micrometre; inside the limits
    from far targets too; bad shapes refused."""
    p = ArmParams(link_length=0.35, joint_limit=1.2)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(300):
        q = rng.uniform(-1.0, 1.0, 3)
        near = np.cumsum(q + rng.normal(0, 0.01, 3))
        target = p.link_length * np.array([1 + np.cos(near).sum(), np.sin(near).sum()])
        got = follow_ik(q, target, p)
        worst = max(worst, float(np.abs(got - _dls_reference(q, target, p.link_length, p.joint_limit)).max()))
        phi = np.cumsum(got)
        tip = np.array([p.link_length * (1 + np.cos(phi).sum()), p.link_length * np.sin(phi).sum()])
        if np.all(np.abs(got) < p.joint_limit):
            assert np.linalg.norm(tip - target) < 1e-6
    assert worst < 1e-12
    for target in rng.uniform(-1.5, 1.5, (50, 2)):  # mostly out of reach
        got = follow_ik(rng.uniform(-1, 1, 3), target, p)
        assert np.all(np.isfinite(got)) and np.all(np.abs(got) <= p.joint_limit)
    with pytest.raises(ValueError, match="shape"):
        follow_ik(np.zeros(2), np.zeros(2), p)


def _servo_run(targets: np.ndarray, p: ArmParams, accel: float, servo: BrakingServo | None) -> np.ndarray:
    """Pulley angles of a double integrator driven by the acceleration mode's own map
    (``pulley_targets``) towards ``targets`` (one per step), by the servo or by the one-step inverse."""
    from cdra_gym.physics.actuation import action_for, pulley_targets

    u, w, out = np.zeros(3), np.zeros(3), []
    for target in targets:
        want = target if servo is None else servo.step(target, u)
        a = action_for(want, "acceleration", u, w, p, accel)
        new = pulley_targets(a, "acceleration", u, w, p, accel)
        u, w = new, (new - u) / p.control_dt
        out.append(u)
    return np.array(out)


def test_the_braking_servo_is_the_one_step_inverse_on_a_smooth_target_and_does_not_overshoot_a_jump():
    """On a target the acceleration limit can follow, the servo asks for the target itself (the
    one-step inverse, to rounding); on a jump by the paper's backlash it settles on it without
    running past it by more than a hundredth of the jump, where the one-step inverse overshoots by
    nearly the jump itself, and within the time of a bang-bang move at the braking reserve."""
    p, accel = ArmParams(), 20.0
    t = np.arange(2000) * p.control_dt
    smooth = np.stack(
        [0.3 * (1 - np.cos(2 * t)), -0.2 * (1 - np.cos(3 * t)), 0.1 * (1 - np.cos(t))], axis=1
    )  # from rest
    np.testing.assert_allclose(_servo_run(smooth, p, accel, BrakingServo(accel, p.control_dt)),
                               _servo_run(smooth, p, accel, None), atol=1e-12)  # fmt: skip
    jump = p.backlash
    step = np.full((1000, 3), jump) * np.array([1.0, -1.0, 0.5])
    braked = _servo_run(step, p, accel, BrakingServo(accel, p.control_dt, reserve=0.5))
    deadbeat = _servo_run(step, p, accel, None)
    over = np.abs(braked).max(axis=0) - np.abs(step[0])
    assert np.all(over <= 0.01 * np.abs(step[0])), over
    assert np.all(np.abs(deadbeat).max(axis=0) - np.abs(step[0]) > 0.9 * np.abs(step[0]))
    settle = 2 * math.sqrt(jump / (0.5 * accel)) / p.control_dt  # steps of a bang-bang move at the reserve
    assert np.all(np.abs(braked[int(1.5 * settle) :] - step[0]) < 1e-6)
    for bad in ({"accel_limit": 0.0, "dt": 0.005}, {"accel_limit": 20.0, "dt": float("nan")},
                {"accel_limit": 20.0, "dt": 0.005, "reserve": 0.0}, {"accel_limit": 20.0, "dt": 0.005, "reserve": 1.5}):  # fmt: skip
        with pytest.raises(ValueError):
            BrakingServo(**bad)


def test_ik_bc_in_acceleration_mode_crosses_the_soft_cables_deadband_without_running_into_the_stops():
    """ik-bc-accel on rhombus-softcable: 0.52 m^2 through the one-step inverse (the links ran into
    their stops, git 05c6fe9's board), a few 1e-4 through the braking servo."""
    from cdra_gym.evaluation import evaluate_task

    got = evaluate_task(agents.make("ik-bc-accel"), "rhombus-softcable")
    assert got["action_mode"] == "acceleration" and got["mse"] < 1e-3, got["mse"]


# ---------------------------------------------------------------------------- registry
def test_make_unknown_agent_lists_valid_names():
    with pytest.raises(ValueError) as err:
        agents.make("no-such-agent")
    for name in ("ik-pi", "hold", "ppo", "sac", "td3", "nn-mpc"):
        assert name in str(err.value)


def test_make_returns_classical_agents():
    assert isinstance(agents.make("ik-pi"), IKPIAgent)
    assert isinstance(agents.make("hold"), HoldAgent)
    assert isinstance(agents.make("ik-bc"), BacklashAgent)


# ---------------------------------------------------------------------------- classical
@pytest.mark.parametrize("mode", ["rate", "position", "acceleration"])
def test_ikpi_tracks_slow_reference_on_physics_plant(mode):
    env = gym.make("CDRA-Track-v0", reference=slow_circle(), action_mode=mode)
    ep = run_episode(env, IKPIAgent(), seed=0)
    dist_mm = np.linalg.norm(ep.ref_pos - ep.ee_pos, axis=1) * 1e3
    assert dist_mm[50:].max() < 3.0, dist_mm.max()
    assert ep.metrics()["rmse_mm"] < 2.0
    assert np.all(np.abs(ep.actions) <= 1.0)


def test_ikpi_respects_max_rate():
    env = gym.make("CDRA-Track-v0", reference=slow_circle(100, radius=0.15))  # fast, near the boundary
    ep = run_episode(env, IKPIAgent(max_rate=0.25), seed=0)
    assert np.abs(ep.actions).max() <= 0.25 + 1e-6


def test_ikpi_rejects_bad_gains():
    with pytest.raises(ValueError, match="kp"):
        IKPIAgent(kp=-1)
    with pytest.raises(ValueError, match="max_rate"):
        IKPIAgent(max_rate=0)
    with pytest.raises(RuntimeError, match="reset"):
        IKPIAgent().act(np.zeros(41), {})


def test_ikbc_tracks_where_no_load_takes_up_the_backlash():
    # gravity 0: the links float inside their deadbands; ik-pi, which holds the pulleys where the
    # backlash would be taken up against gravity, loses the arm, the inverse deadband does not
    def run(agent):
        env = gym.make("CDRA-Circle-Horizontal-v0", max_episode_steps=1000)
        return run_episode(env, agent, seed=0).metrics()

    bc, pi = run(BacklashAgent()), run(IKPIAgent())
    assert bc["mse"] < 1e-4, bc
    assert pi["mse"] > 100 * bc["mse"], (pi["mse"], bc["mse"])
    assert bc["max_error_mm"] < 30.0, bc


def test_ikbc_measures_the_backlash_it_is_not_told():
    # the agent's nominal model says pi/3; the plant's cables have 1.4 rad of play
    env = gym.make("CDRA-Rhombus-Horizontal-v0", params={"backlash": 1.4}, max_episode_steps=1000)
    agent = BacklashAgent(params=ArmParams(gravity=0.0))
    assert run_episode(env, agent, seed=0).metrics()["mse"] < 1e-4


def test_ikbc_holds_the_loaded_side_under_gravity():
    env = gym.make("CDRA-Circle-v0", max_episode_steps=1000)
    assert run_episode(env, BacklashAgent(), seed=0).metrics()["mse"] < 1e-6


def test_ikbc_takes_the_play_of_the_plant_it_starts_on():
    """On a plant with less play than its nominal model (a drawn backlash of 0.064 rad against
    pi/3), ik-bc takes each loaded cable's half backlash from the arm at rest before its first step:
    no pulley step at the rate limit, no slip, and the rhombus's own start error (43 mm on the paper's
    plant) instead of an arm thrown 1.6 m off its path."""
    env = gym.make("CDRA-Rhombus-v0", randomize={"backlash": (0.0, 0.1)})
    ep = run_episode(env, BacklashAgent(), seed=0, max_steps=200)
    assert env.unwrapped.params.backlash < 0.1 < env.unwrapped.base_params.backlash
    assert np.abs(ep.actions[0]).max() < 0.2
    assert not ep.cable_at_slip.any()
    assert np.linalg.norm(ep.ee_pos - ep.ref_pos, axis=1).max() < 0.05


def test_ikbc_rejects_bad_settings_and_unmeasured_links():
    with pytest.raises(ValueError, match="landing"):
        BacklashAgent(landing=1.0)
    with pytest.raises(ValueError, match="gain"):
        BacklashAgent(gain=float("nan"))
    with pytest.raises(RuntimeError, match="reset"):
        BacklashAgent().act(np.zeros(41), {})
    env = gym.make("CDRA-Circle-Horizontal-v0")
    _, info = env.reset(seed=0)
    agent = BacklashAgent()
    agent.reset(env)
    info = {**info, "joint_angles": np.full(3, np.nan)}
    with pytest.raises(ValueError, match="link angles"):
        agent.act(np.zeros(1), info)


@pytest.mark.parametrize("mode", ["rate", "position", "acceleration"])
def test_hold_keeps_pulleys(mode):
    env = gym.make("CDRA-Circle-v0", action_mode=mode)
    ep = run_episode(env, HoldAgent(), seed=0, max_steps=50)
    np.testing.assert_allclose(
        ep.pulley_angles, np.broadcast_to(ep.pulley_angles[0], ep.pulley_angles.shape), atol=1e-6
    )
    # the reference moves away and the arm does not follow
    assert np.linalg.norm(ep.ref_pos[-1] - ep.ee_pos[-1]) > 1e-3


def test_ikpi_moves_the_pulleys_as_in_rate_mode():
    """The agent asks the env for the inverse map, so position mode realises rate mode's pulley
    moves (acceleration mode cannot: it starts the pulleys at 20 rad/s^2, rate mode at once)."""
    eps = {}
    for mode in ("rate", "position"):
        env = gym.make("CDRA-Track-v0", reference=slow_circle(100), action_mode=mode)
        eps[mode] = run_episode(env, IKPIAgent(), seed=0)
    np.testing.assert_allclose(eps["position"].pulley_angles, eps["rate"].pulley_angles, atol=1e-5)


# ---------------------------------------------------------------------------- RL config
def test_shipped_yaml_holds_a_complete_recipe_for_every_env_and_algo():
    for env_id in cdra_gym.ENV_IDS:
        for algo in ALGOS:
            recipe = load_recipe(algo, env_id)  # raises without n_timesteps or seed
            cfg = recipe.config
            assert cfg.algo == algo and cfg.n_envs >= 1
            assert "action_mode" in cfg.env_kwargs
            assert recipe.n_timesteps >= 1 and "seed" not in cfg.hyperparams
            assert cfg == load_config(algo, env_id)
    with pytest.raises(ValueError, match="no n_timesteps"):
        load_recipe("sac", "CDRA-Track-v0", path=Path(__file__).parents[1] / "agents/rl/sweep_base.yaml")


def _steps_trained(cfg: TrainConfig, n_timesteps: int) -> int:
    """The num_timesteps SB3 ends at when asked for n_timesteps: PPO collects n_steps per env
    between updates, the off-policy algorithms train_freq steps per env."""
    chunk = cfg.n_envs * int(cfg.hyperparams.get("n_steps" if cfg.algo == "ppo" else "train_freq", 1))
    return math.ceil(n_timesteps / chunk) * chunk


def test_every_shipped_checkpoint_was_trained_with_its_recipe():
    """The recorded config, seed and training length of each checkpoint in agents/rl/checkpoints
    (its .json and the model zip's own record) are what load_recipe gives for its env and algo; a
    checkpoint selected from within a run (the .json says how) is one of that run's checkpoints."""
    found = sorted(CHECKPOINTS.glob("*.json"))
    assert sorted(p.name.split("-", 1)[0] for p in found) == sorted(ALGOS)
    for path in found:
        meta = json.loads(path.read_text())
        recorded = TrainConfig.from_dict(meta["config"])  # fills fields added since with their defaults
        recipe = load_recipe(recorded.algo, recorded.env_id, SHIPPED_RECIPES)
        assert path.stem == f"{recorded.algo}-{recorded.env_id}"
        assert recorded.to_dict() == recipe.config.to_dict(), path.name
        with zipfile.ZipFile(path.with_suffix(".zip")) as z:
            model = json.loads(z.read("data"))
        assert meta["seed"] == model["seed"] == recipe.seed, path.name
        assert meta["timesteps"] == model["_total_timesteps"] == recipe.n_timesteps, path.name
        steps = _steps_trained(recipe.config, recipe.n_timesteps)
        if "selection" in meta:  # a checkpoint of the run, saved between two rollouts
            assert meta["num_timesteps"] == model["num_timesteps"] < steps, path.name
            assert model["num_timesteps"] % _steps_trained(recipe.config, 1) == 0, path.name
        else:
            assert meta["num_timesteps"] == model["num_timesteps"] == steps, path.name


def test_yaml_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="CDRA-Nope"):
        load_config("sac", "CDRA-Nope-v0")
    with pytest.raises(ValueError, match="not_a_keyword"):
        load_config("sac", "CDRA-Track-v0", overrides={"not_a_keyword": 1})
    bad = tmp_path / "bad.yaml"
    bad.write_text("CDRA-Track-v0:\n  sac: !!python/object/apply:os.system ['echo no']\n")
    with pytest.raises(yaml.YAMLError):
        load_config("sac", "CDRA-Track-v0", path=bad)


def test_policy_transform_round_trip():
    t = PolicyTransform(error_gain=10.0, action_scale=0.5, preview_length=2)
    obs = np.arange(25, dtype=np.float32)
    out = t.obs(obs)
    np.testing.assert_array_equal(out[:4], obs[:4])
    np.testing.assert_allclose(out[4:10], obs[4:10] * 10)
    np.testing.assert_array_equal(out[10:], obs[10:])
    np.testing.assert_allclose(t.action(np.array([2.0, -0.5, 0.2])), [0.5, -0.25, 0.1])
    with pytest.raises(ValueError):
        PolicyTransform(action_scale=0)
    with pytest.raises(ValueError, match="length 25"):
        t.obs(np.zeros(24))


def test_policy_transform_drops_groups_scales_speeds_and_appends_the_previous_action():
    t = PolicyTransform(
        preview_length=2, drop=("ee", "deflection"), velocity_gain=0.5, prev_action=True
    )  # fmt: skip
    layout = observation_layout(2)
    obs = np.arange(25, dtype=np.float32)
    out = t.obs(obs, np.array([0.1, 2.0, -0.3]))
    assert out.shape == (25 - 2 - 3 + 3,)
    np.testing.assert_array_equal(out[:2], obs[layout["ref"]])
    speeds = obs[layout["pulley_speeds"]] * 0.5
    np.testing.assert_allclose(out[2 + 6 + 3 : 2 + 6 + 6], speeds)
    np.testing.assert_allclose(out[-3:], [0.1, 1.0, -0.3])  # clipped to the action box
    np.testing.assert_array_equal(t.obs(obs)[-3:], 0.0)
    with pytest.raises(ValueError, match="unknown observation groups"):
        PolicyTransform(drop=("velocity",))
    env = TransformWrapper(gym.make("CDRA-Track-v0", action_mode="position", preview_length=2), t)
    first, _ = env.reset(seed=0)
    assert env.observation_space.shape == first.shape and env.observation_space.contains(first)
    nxt, *_ = env.step(np.array([0.5, -0.5, 0.0], np.float32))
    np.testing.assert_allclose(nxt[-3:], [0.5, -0.5, 0.0])


# ---------------------------------------------------------------------------- training
def test_a_learning_curve_row_covers_at_most_curve_window_steps_of_one_env(tmp_path, tiny_hyperparams):
    """20 s training references outlast a quick training: its curve still has a row per env every
    CURVE_WINDOW steps (and one where an episode ends), each one's error the mean over its steps."""
    from agents.rl.train import CURVE_WINDOW, read_learning_curve

    out = tmp_path / "sac"
    recipe = tiny_hyperparams("sac", env_kwargs={"duration": 3.0})  # 600 steps per episode
    train(
        "sac", "CDRA-Track-v0", 1400, seed=0, out=out, progress_bar=False, hyperparams=recipe,
        overrides={"learning_starts": 100, "batch_size": 32}, checkpoint_freq=10_000,
    )  # fmt: skip
    rows = read_learning_curve(out / "learning_curve.csv")
    # per env 700 steps: windows of 250 and 250, the episode's last 100, and 100 of the next episode
    # that no row covers yet (2 envs: the run's step count is twice each env's)
    assert CURVE_WINDOW == 250
    assert rows["length"].tolist() == [250, 250, 250, 250, 100, 100]
    assert rows["timesteps"].tolist() == [500, 500, 1000, 1000, 1200, 1200]
    assert np.all(rows["mean_error_mm"] > 0) and np.all(rows["return"] < 0)


def test_train_sac_smoke_writes_model_config_and_curve(tmp_path, tiny_hyperparams):
    out = tmp_path / "sac"
    meta = train(
        "sac", "CDRA-Track-v0", 300, seed=3, out=out, progress_bar=False, hyperparams=tiny_hyperparams("sac"),
        overrides={"learning_starts": 100, "batch_size": 32}, checkpoint_freq=100,
    )  # fmt: skip
    assert (out / "model.zip").exists() and (out / "tb").is_dir()
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["seed"] == 3 and cfg["num_timesteps"] == meta["num_timesteps"] == 300
    assert cfg["git_revision"] and cfg["config"]["hyperparams"]["learning_starts"] == 100
    assert cfg["config"]["env_kwargs"]["duration"] == 0.25
    curve = (out / "learning_curve.csv").read_text().splitlines()
    assert curve[0].startswith("timesteps,mean_error_mm") and len(curve) > 2
    assert sorted(p.name for p in (out / "checkpoints").glob("rl_model_*_steps.zip"))
    with pytest.raises(FileExistsError):
        train("sac", "CDRA-Track-v0", 300, seed=3, out=out, progress_bar=False)

    # loaded as an agent: deterministic, in the action space, on the plain paper env
    agent = make_sac(path=out)
    env = gym.make("CDRA-Circle-v0", action_mode=cfg["config"]["env_kwargs"]["action_mode"])
    obs, info = env.reset(seed=0)
    agent.reset(env)
    a1, a2 = agent.act(obs, info), agent.act(obs, info)
    np.testing.assert_array_equal(a1, a2)
    assert env.action_space.contains(a1)
    assert agent.training_steps == 300
    other = "rate" if cfg["config"]["env_kwargs"]["action_mode"] == "position" else "position"
    with pytest.raises(ValueError, match="action_mode"):
        agent.reset(gym.make("CDRA-Circle-v0", action_mode=other))


def test_acceleration_mode_policy_is_evaluated_with_its_accel_limit(tmp_path, tiny_hyperparams):
    hp = tiny_hyperparams("td3", env_kwargs={"action_mode": "acceleration", "accel_limit": 10.0})
    out = tmp_path / "td3-accel"
    train("td3", "CDRA-Track-v0", 200, seed=0, out=out, progress_bar=False, hyperparams=hp,
          overrides={"learning_starts": 100, "batch_size": 16})  # fmt: skip
    agent = agents.make("td3", path=out)
    assert agent.action_kwargs == {"action_mode": "acceleration", "accel_limit": 10.0}
    env = gym.make("CDRA-Circle-v0", **agent.action_kwargs)
    ep = run_episode(env, agent, seed=0, max_steps=20)
    assert np.isfinite(ep.ee_pos).all()
    with pytest.raises(ValueError, match="accel_limit"):
        agent.reset(gym.make("CDRA-Circle-v0", action_mode="acceleration"))


def test_train_resume_continues_from_checkpoint(tmp_path, tiny_hyperparams):
    hp = tiny_hyperparams("td3")
    kw = dict(
        progress_bar=False, hyperparams=hp, overrides={"learning_starts": 50, "batch_size": 16}, checkpoint_freq=100
    )
    out = tmp_path / "td3"
    train("td3", "CDRA-Track-v0", 200, seed=0, out=out, **kw)
    (out / "model.zip").unlink()
    (out / "config.json").unlink()  # as if interrupted after the 200-step checkpoint
    meta = train("td3", "CDRA-Track-v0", 300, seed=0, out=out, resume=True, **kw)
    assert meta["resumed_from"] == 200 and meta["num_timesteps"] == 300
    again = train("td3", "CDRA-Track-v0", 300, seed=0, out=out, resume=True, **kw)
    assert again["num_timesteps"] == 300 and again["resumed_from"] == 200  # finished: left as it is


def test_train_cli_ppo(tmp_path, capsys):
    hp = tiny_recipe_file(tmp_path, "ppo", n_steps=32, batch_size=32, n_epochs=1)
    out = tmp_path / "ppo"
    args = ["--algo", "ppo", "--env", "CDRA-Track-v0", "--timesteps", "128", "--seed", "1", "--out", str(out)]
    assert train_main([*args, "--hyperparams", str(hp), "--no-progress"]) == 0
    assert "trained ppo" in capsys.readouterr().out
    assert json.loads((out / "config.json").read_text())["config"]["n_envs"] == 2


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="agents.rl.train"):
        make_sac(path=tmp_path / "nothing-here")


def test_unreached_weight_penalises_commands_beyond_the_pulleys_reach():
    plain = TransformWrapper(gym.make("CDRA-Circle-v0", action_mode="position"), PolicyTransform())
    shaped = TransformWrapper(
        gym.make("CDRA-Circle-v0", action_mode="position"), PolicyTransform(unreached_weight=2.0)
    )  # fmt: skip
    plain.reset(seed=0)
    shaped.reset(seed=0)
    far = np.array([1.0, -1.0, 0.0], np.float32)  # pi rad away: beyond one step's reach
    _, r0, *_, info0 = plain.step(far)
    _, r1, *_, info1 = shaped.step(far)
    unreached = np.abs(far * np.pi - info1["pulley_angles"]).sum()
    assert unreached > 1.0
    np.testing.assert_allclose(r1, r0 - 2.0 * unreached)
    assert info1["reward_unreached"] == pytest.approx(-2.0 * unreached)


def test_action_repeat_holds_each_action_for_that_many_env_steps():
    env = TransformWrapper(gym.make("CDRA-Circle-v0", action_mode="position"), PolicyTransform(action_repeat=3))
    ref = gym.make("CDRA-Circle-v0", action_mode="position")
    env.reset(seed=0)
    ref.reset(seed=0)
    a = np.array([0.2, -0.1, 0.05], np.float32)
    _, reward, *_, info = env.step(a)
    total = sum(ref.step(a)[1] for _ in range(3))
    assert info["step"] == 3
    assert reward == pytest.approx(total)
    with pytest.raises(ValueError, match="action_repeat"):
        PolicyTransform(action_repeat=0)


def test_an_algorithm_section_may_override_env_kwargs_and_transform(tmp_path):
    data = yaml.safe_load(SHIPPED_RECIPES.read_text())
    data["CDRA-Track-v0"]["ppo"] = {
        **data["CDRA-Track-v0"]["ppo"],
        "env_kwargs": {"action_mode": "rate"},
        "transform": {"prev_action": True},
    }
    path = tmp_path / "hp.yaml"
    path.write_text(yaml.safe_dump(data))
    ppo, sac = load_config("ppo", "CDRA-Track-v0", path), load_config("sac", "CDRA-Track-v0", path)
    assert ppo.env_kwargs["action_mode"] == "rate" and ppo.env_kwargs["duration"] == sac.env_kwargs["duration"]
    assert ppo.transform.prev_action and not sac.transform.prev_action
    assert ppo.transform.error_gain == sac.transform.error_gain
    assert "env_kwargs" not in ppo.hyperparams


def test_ikpi_takes_over_from_the_pose_the_arm_is_in():
    env = gym.make("CDRA-Track-v0", reference=slow_circle(200))
    obs, info = env.reset(seed=0)
    agent = IKPIAgent()
    q = np.array([0.3, -0.2, 0.1])
    agent.take_over(env, q)
    np.testing.assert_allclose(agent._q, q)
    agent.take_over(env, np.array([2.0, -2.0, 0.0]))  # beyond the joint limits: clipped
    assert np.abs(agent._q).max() <= env.unwrapped.params.joint_limit
    assert env.action_space.contains(np.asarray(agent.act(obs, info), dtype=np.float32))


@pytest.mark.parametrize("name", ["ik-pi", "ik-bc"])
def test_classical_agents_start_from_the_pose_the_env_is_in(name):
    """Issue 23, item 6: a random CDRA-Track-v0 reference starts the arm at the pose it was drawn
    from, not at inverse_kinematics(reference[0]) (another pose reaching the same point); an agent
    that started its path there tracked it at MSE 2.05e-2 (seed 0, 10 s) against 6.4e-10 with the
    same reference fixed. Now both are small, and the agent's path starts at the env's pose."""
    from cdra_gym.physics import inverse_kinematics

    for seed in (0, 2):
        env = gym.make("CDRA-Track-v0", duration=1.0)
        env.reset(seed=seed)
        base = env.unwrapped
        assert np.abs(base.start_joint_angles - inverse_kinematics(base.reference[0], base.params)).max() > 0.5
        random = run_episode(env, agents.make(name), seed=seed).metrics()["mse"]
        fixed = gym.make("CDRA-Track-v0", reference=base.reference.copy())
        assert random < 1e-5 and random < 10 * run_episode(fixed, agents.make(name), seed=seed).metrics()["mse"]


def test_agents_start_from_a_noisy_start_pose():
    from cdra_gym.physics import forward_kinematics, inverse_kinematics

    env = gym.make("CDRA-Track-v0", duration=1.0, init_noise=0.05)
    env.reset(seed=0)
    base = env.unwrapped
    q = base.start_joint_angles
    pi, bc = IKPIAgent(), BacklashAgent()
    pi.reset(env)
    bc.reset(env)
    np.testing.assert_array_equal(pi._q, q)
    # the path starts on the reference's first point, from the arm's pose (not from the IK's)
    np.testing.assert_allclose(forward_kinematics(bc.path._q, base.params), base.reference[0], atol=1e-9)
    assert np.abs(bc.path._q - q).max() < 0.1 < np.abs(bc.path._q - inverse_kinematics(base.reference[0])).max()
    with pytest.raises(RuntimeError, match="reset"):
        gym.make("CDRA-Rhombus-v0").unwrapped.start_joint_angles  # noqa: B018
