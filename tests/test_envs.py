"""The Gymnasium environments: API conformance, determinism, rewards, bad input, docs."""

from __future__ import annotations

import inspect
import pickle
import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import cdra_gym
from cdra_gym.envs import CDRAEnv, CircleEnv, RhombusEnv, TrackEnv
from cdra_gym.envs.cdra_env import observation_layout
from cdra_gym.physics import forward_kinematics

INFO_KEYS = (
    "ee_pos",
    "ref_pos",
    "tracking_error",
    "pulley_angles",
    "joint_angles",
    "joint_velocities",
    "cable_tension",
    "joint_on_stop",
    "cable_slack",
    "cable_at_slip",
)


@pytest.mark.parametrize("env_id", cdra_gym.ENV_IDS)
def test_gymnasium_check_env(env_id):
    check_env(gym.make(env_id).unwrapped, skip_render_check=False)


@pytest.mark.parametrize("env_id", cdra_gym.ENV_IDS)
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check

    sb3_check(gym.make(env_id).unwrapped, warn=True)


def _rollout(env, seed, n=300):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(n):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        out.append(np.concatenate([obs, [reward], info["cable_tension"]]))
    return out


@pytest.mark.parametrize("env_id", cdra_gym.ENV_IDS)
def test_same_seed_same_rollout(env_id):
    a = _rollout(gym.make(env_id), 7)
    b = _rollout(gym.make(env_id), 7)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_track_seeds_draw_different_references():
    env = gym.make("CDRA-Track-v0")
    env.reset(seed=1)
    r1 = env.unwrapped.reference.copy()
    env.reset(seed=2)
    assert not np.allclose(r1, env.unwrapped.reference)


def test_full_amplitude_references_start_on_their_first_point():
    # amplitude 1 reaches the joint limits, where the inverse kinematics may not find the pose:
    # the episode starts from the joint angles the reference was drawn from.
    env = gym.make("CDRA-Track-v0", amplitude=1.0)
    spans = []
    for seed in range(30):
        _, info = env.reset(seed=seed)
        assert info["tracking_error"] < 1e-9
        spans.append(np.abs(info["joint_angles"]).max())
    assert max(spans) > 0.6 * cdra_gym.ArmParams().joint_limit


def test_amplitude_above_one_dwells_on_the_joint_stops():
    from cdra_gym.envs.references import random_reference

    p = cdra_gym.ArmParams()
    at_stop = {}
    for amp in (1.0, 1.2):
        rng = np.random.default_rng(0)
        q = np.concatenate(
            [random_reference(rng, p, 5.0, amplitude=amp, return_joint_angles=True)[1] for _ in range(40)]
        )
        assert np.abs(q).max() <= p.joint_limit
        at_stop[amp] = float((np.abs(q) >= p.joint_limit - 1e-9).any(axis=1).mean())
    assert at_stop[1.0] < 0.01 and 0.1 < at_stop[1.2] < 0.4


def test_pickled_env_steps_like_the_original():
    env = gym.make("CDRA-Circle-v0")
    env.reset(seed=0)
    for _ in range(50):
        env.step(np.array([0.5, -0.3, 0.2]))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(50):
        a = np.array([-0.2, 0.4, 0.9])
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


def test_async_vector_env():
    envs = gym.make_vec("CDRA-Rhombus-v0", 2, vectorization_mode="async")
    try:
        obs, info = envs.reset(seed=0)
        assert obs.shape == (2, 41)
        obs, reward, term, trunc, info = envs.step(np.zeros((2, 3), dtype=np.float32))
        assert reward.shape == (2,) and np.all(np.isfinite(obs))
    finally:
        envs.close()


def test_paper_tasks_start_at_home_and_last_4000_steps():
    for env_id, first in (("CDRA-Rhombus-v0", (1.6, 0.0)), ("CDRA-Circle-v0", (1.6, 0.0))):
        env = gym.make(env_id)
        _, info = env.reset(seed=0)
        np.testing.assert_allclose(info["ee_pos"], first, atol=1e-9)
        np.testing.assert_allclose(info["joint_angles"], 0.0, atol=1e-12)
        steps, done = 0, False
        while not done:
            _, _, term, trunc, info = env.step(np.zeros(3))
            steps += 1
            done = term or trunc
        assert steps == 4000 and trunc and not term
        np.testing.assert_allclose(info["ref_pos"], first, atol=1e-9)


@pytest.mark.parametrize("env_id", ["CDRA-Rhombus-v0", "CDRA-Circle-SoftCable-v0"])
def test_a_paper_task_lasts_20_s_at_any_control_dt(env_id):
    # the reference is the one source of the episode length: no TimeLimit of 4000 steps cuts it
    env = gym.make(env_id, params={"control_dt": 0.0025})
    assert env.spec.max_episode_steps is None
    env.reset(seed=0)
    steps, trunc = 0, False
    while not trunc:
        _, _, term, trunc, info = env.step(np.zeros(3))
        assert not term
        steps += 1
    assert steps == 8000 and info["time"] == pytest.approx(20.0)
    with pytest.raises(RuntimeError, match="truncated at step 8000"):
        env.step(np.zeros(3))


def test_rhombus_and_circle_pass_through_the_papers_points():
    ref = gym.make("CDRA-Rhombus-v0").unwrapped.reference
    for k, point in zip(
        (0, 1000, 2000, 3000, 4000), ((1.6, 0), (1.4, 0.4), (1.2, 0), (1.4, -0.4), (1.6, 0)), strict=True
    ):
        np.testing.assert_allclose(ref[k], point, atol=1e-12)
    circ = gym.make("CDRA-Circle-v0").unwrapped.reference
    np.testing.assert_allclose(np.linalg.norm(circ - [1.45, 0.0], axis=1), 0.15)
    assert circ[1000, 1] > 0.149  # counter-clockwise: a quarter turn later it is at the top


def test_reward_equals_the_sum_of_its_terms_and_info_is_fresh():
    env = gym.make("CDRA-Circle-v0", smooth_weight=0.5)
    obs, info = env.reset(seed=0)
    for key in INFO_KEYS:
        assert key in info
    rng = np.random.default_rng(0)
    for _ in range(100):
        obs, reward, _, _, info = env.step(rng.uniform(-1.5, 1.5, 3))
        assert reward == info["reward_track"] + info["reward_smooth"] + info["reward_slip"]
        assert info["tracking_error"] == pytest.approx(np.linalg.norm(info["ref_pos"] - info["ee_pos"]))
        assert env.observation_space.contains(obs)
    info["ee_pos"][:] = 99.0  # changing what we were given must not touch the env
    _, _, _, _, info2 = env.step(np.zeros(3))
    assert np.all(np.abs(info2["ee_pos"]) < 2.0)


def test_slip_term_counts_the_cables_at_their_slip_force():
    # winding every pulley on at full acceleration drives the links onto their stops, where the
    # cables reach their slip force
    env = gym.make("CDRA-Track-v0", action_mode="acceleration", slip_weight=0.75, duration=10.0)
    env.reset(seed=0)
    slipped = 0
    for _ in range(1500):
        _, reward, _, _, info = env.step(np.ones(3))
        n = int(info["cable_at_slip"].sum())
        slipped += n
        assert info["reward_slip"] == -0.75 * n
        assert reward == info["reward_track"] + info["reward_smooth"] + info["reward_slip"]
    assert slipped > 0
    with pytest.raises(ValueError, match="slip_weight"):
        gym.make("CDRA-Track-v0", slip_weight=-1.0)


@pytest.mark.parametrize("bad", [np.array([np.nan, 0, 0]), np.array([np.inf, 0, 0]), np.zeros(2), np.zeros((3, 1))])
def test_bad_actions_raise(bad):
    env = gym.make("CDRA-Rhombus-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


def test_out_of_range_actions_are_clipped():
    a, b = gym.make("CDRA-Rhombus-v0").unwrapped, gym.make("CDRA-Rhombus-v0").unwrapped
    a.reset(seed=0)
    b.reset(seed=0)
    oa, *_ = a.step(np.array([5.0, -7.0, 1.0]))
    ob, *_ = b.step(np.array([1.0, -1.0, 1.0]))
    np.testing.assert_array_equal(oa, ob)


def test_acceleration_mode_bounds_the_pulley_acceleration():
    env = gym.make("CDRA-Rhombus-v0", action_mode="acceleration").unwrapped
    obs, info = env.reset(seed=0)
    speeds = observation_layout(env.preview_length)["pulley_speeds"]
    assert np.all(obs[speeds] == 0)
    dt, limit = env.params.control_dt, env.accel_limit
    rng = np.random.default_rng(0)
    prev_angles, prev_speed, fastest = info["pulley_angles"], np.zeros(3), 0.0
    for k in range(400):
        # bang-bang for a while (the speed builds up), then random
        a = np.full(3, 1.0 if (k // 50) % 2 == 0 else -1.0) if k < 200 else rng.uniform(-1, 1, 3)
        obs, _, _, _, info = env.step(a)
        speed = (info["pulley_angles"] - prev_angles) / dt
        np.testing.assert_allclose(obs[speeds], speed, atol=1e-4)
        free = np.abs(info["pulley_angles"]) < env.params.pulley_range - 1e-9  # a pulley at its range stops
        assert np.all(np.abs(speed - prev_speed)[free] <= limit * dt * (1 + 1e-9) + 1e-12)
        prev_angles, prev_speed, fastest = info["pulley_angles"], speed, max(fastest, np.abs(speed).max())
    assert fastest > 10 * limit * dt  # the speed did build up over the steps


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"reference": np.zeros((10, 3))}, "shape"),
        ({"reference": np.array([[1.6, 0.0], [np.nan, 0.0]])}, "finite"),
        ({"action_mode": "torque"}, "action_mode"),
        ({"accel_limit": 0.0}, "accel_limit"),
        ({"accel_limit": float("nan")}, "accel_limit"),
        ({"params": {"no_such_field": 1}}, "no_such_field"),
        ({"randomize": {"payload_mass": (0.2, 0.1)}}, "payload_mass"),
        ({"duration": -1.0}, "duration"),
        ({"amplitude": 2.5}, "amplitude"),
        ({"amplitude": 0.0}, "amplitude"),
    ],
)
def test_bad_kwargs_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("CDRA-Track-v0", **kwargs)


def test_custom_reference_and_unreachable_start():
    ref = np.stack([np.linspace(1.5, 1.3, 200), np.linspace(0.0, 0.2, 200)], axis=1)
    env = gym.make("CDRA-Track-v0", reference=ref)
    _, info = env.reset(seed=0)
    np.testing.assert_allclose(info["ee_pos"], ref[0], atol=1e-9)
    with pytest.raises(ValueError, match="workspace"):
        gym.make("CDRA-Track-v0", reference=np.full((5, 2), 3.0)).reset(seed=0)


def test_randomisation_is_opt_in_and_seeded():
    env = gym.make("CDRA-Circle-v0", randomize={"payload_mass": (0.0, 0.2)}, init_noise=0.05).unwrapped
    env.reset(seed=3)
    m1, q1 = env.params.payload_mass, env.sim.state().joint_angles
    env.reset(seed=3)
    assert env.params.payload_mass == m1 and 0.0 <= m1 <= 0.2
    np.testing.assert_array_equal(env.sim.state().joint_angles, q1)
    plain = gym.make("CDRA-Circle-v0").unwrapped
    plain.reset(seed=3)
    assert plain.params == cdra_gym.ArmParams()


def test_rgb_array_render_draws_the_arm():
    env = gym.make("CDRA-Rhombus-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.array([1.0, 0.0, -1.0]))
    frame = env.render()
    assert frame.shape == (640, 640, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5
    env.close()


def test_a_recorded_episode_draws_without_its_env():
    from cdra_gym.envs.rendering import Frame, Renderer

    env = gym.make("CDRA-Circle-Randomized-v0", render_mode="rgb_array")
    _, info = env.reset(seed=2)
    infos, live = [info], []
    for k in range(30):
        infos.append(env.step(np.array([np.sin(k / 5), 0.5, -1.0]))[4])
        live.append(env.render())
    params, reference = env.unwrapped.params, env.unwrapped.reference.copy()
    env.close()
    del env
    # the record: the infos, the episode's params and its reference; nothing of the env
    renderer = Renderer("rgb_array")
    trace = [i["ee_pos"] for i in infos]
    for k in (0, 14, 29):
        frame = renderer.draw(Frame.from_info(infos[k + 1], params, reference, trace[: k + 2]), params)
        np.testing.assert_array_equal(frame, live[k])
    # the pictures differ as the arm moves
    assert np.any(live[0] != live[29])


def _documented_defaults(doc: str) -> dict[str, str]:
    section = doc.split("## Arguments", 1)[1].split("##", 1)[0]
    return {
        m.group(1): m.group(2).strip()
        for m in re.finditer(r"^\s*\| (\w+) \| ([^|]+) \|", section, re.M)
        if m.group(1) != "argument"
    }


@pytest.mark.parametrize("cls", [CDRAEnv, RhombusEnv, CircleEnv, TrackEnv])
def test_docstring_arguments_match_the_signature(cls):
    documented = _documented_defaults(cls.__doc__)
    params = dict(inspect.signature(CDRAEnv.__init__).parameters)
    params.pop("self")
    params.pop("reference")
    if cls is TrackEnv:
        params.update(
            {
                k: v
                for k, v in inspect.signature(TrackEnv.__init__).parameters.items()
                if k in ("reference", "duration", "amplitude", "family")
            }
        )
    assert set(documented) == set(params), f"documented {sorted(documented)} vs signature {sorted(params)}"
    for name, param in params.items():
        assert documented[name] == repr(param.default).replace("'", '"'), name


def test_human_render_opens_a_window(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = gym.make("CDRA-Circle-v0", render_mode="human")
    env.reset(seed=0)
    env.step(np.zeros(3))
    assert env.render() is None
    env.close()


def test_observation_layout_matches_the_observation():
    from cdra_gym.envs.cdra_env import observation_layout

    env = gym.make("CDRA-Track-v0", preview_length=3)
    obs, info = env.reset(seed=4)
    obs, *_, info = env.step(np.array([0.3, -0.2, 0.1]))
    layout = observation_layout(3)
    assert max(s.stop for s in layout.values()) == obs.shape[0]
    np.testing.assert_allclose(obs[layout["ee"]], info["ee_pos"], atol=1e-6)
    np.testing.assert_allclose(obs[layout["ref"]], info["ref_pos"], atol=1e-6)
    np.testing.assert_allclose(obs[layout["pulley_angles"]], info["pulley_angles"], atol=1e-6)
    np.testing.assert_allclose(obs[layout["joint_angles"]], info["joint_angles"], atol=1e-6)
    np.testing.assert_allclose(obs[layout["joint_speeds"]], info["joint_velocities"], atol=1e-5)


# ---------------------------------------------------------------------------- the harder worlds
def test_every_world_is_registered_for_every_task_without_a_time_limit():
    from cdra_gym.envs.presets import TASKS, WORLDS, env_id

    assert len(cdra_gym.ENV_IDS) == len(set(cdra_gym.ENV_IDS)) == len(TASKS) * (1 + len(WORLDS))
    for world in WORLDS:
        for task in TASKS:
            spec = gym.spec(env_id(task, world))
            assert spec.max_episode_steps is None  # the reference sets the episode length
            env = gym.make(spec.id).unwrapped
            assert type(env) is TASKS[task]
            for name, value in WORLDS[world].params.items():
                assert getattr(env.base_params, name) == value
            assert set(env.randomize) == set(WORLDS[world].randomize)


def test_readme_lists_every_id():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for env_id in cdra_gym.ENV_IDS:
        assert f"`{env_id}`" in readme, env_id


def test_user_kwargs_merge_over_a_preset():
    env = gym.make("CDRA-Circle-SoftCable-v0", params={"payload_mass": 0.2, "cable_damping": 0.1}).unwrapped
    assert (env.base_params.cable_stiffness, env.base_params.cable_damping, env.base_params.payload_mass) == (
        50.0,
        0.1,
        0.2,
    )
    # an ArmParams is a complete parameter set
    assert gym.make("CDRA-Rhombus-Horizontal-v0", params=cdra_gym.ArmParams()).unwrapped.base_params.gravity == 9.81
    env = gym.make("CDRA-Track-Randomized-v0", randomize={"payload_mass": (0.1, 0.1)}, duration=1.0).unwrapped
    env.reset(seed=0)
    assert env.params.payload_mass == 0.1 and env.params.cable_stiffness != cdra_gym.ArmParams().cable_stiffness
    assert env.duration == 1.0


def test_every_corner_of_the_randomised_box_builds_and_steps():
    import itertools

    from cdra_gym.envs.presets import WORLDS

    box = WORLDS["Randomized"].randomize
    for corner in itertools.product(*((b[0], b[1]) for b in box.values())):
        env = gym.make("CDRA-Track-v0", params=dict(zip(box, corner, strict=True)), duration=0.5)
        env.reset(seed=0)
        env.action_space.seed(0)
        for _ in range(20):
            obs, *_, info = env.step(env.action_space.sample())
        chain_gap = np.linalg.norm(info["ee_pos"] - forward_kinematics(info["joint_angles"], env.unwrapped.params))
        assert np.all(np.isfinite(obs)) and chain_gap < 1e-6


def test_log_uniform_ranges_draw_across_the_decades():
    env = gym.make("CDRA-Circle-v0", randomize={"cable_stiffness": (1e3, 1e5, "log")}).unwrapped
    draws = []
    for seed in range(200):
        env.reset(seed=seed)
        draws.append(env.params.cable_stiffness)
    draws = np.log10(draws)
    assert draws.min() >= 3 and draws.max() <= 5
    # uniform in log10: half the draws below 1e4 (a uniform draw would put 9% there)
    assert 0.4 < np.mean(draws < 4) < 0.6


@pytest.mark.parametrize(
    "randomize, match",
    [
        ({"cable_stiffness": (1e3, 1e5, "cubic")}, "third entry"),
        ({"payload_mass": (0.0, 0.5, "log")}, "low > 0"),
        ({"payload_mass": (0.0,)}, "pair"),
    ],
)
def test_bad_randomize_ranges_raise(randomize, match):
    with pytest.raises(ValueError, match=match):
        gym.make("CDRA-Circle-v0", randomize=randomize)


def test_presets_page_is_rendered_from_its_json(tmp_path):
    import shutil
    from pathlib import Path

    from benchmarks import presets

    docs = Path(__file__).resolve().parents[1] / "docs"
    shutil.copy(docs / "presets.json", tmp_path / "presets.json")
    presets.main(["--out", str(tmp_path), "--render-only"])
    assert (tmp_path / "presets.md").read_text() == (docs / "presets.md").read_text()


@pytest.mark.parametrize("env_id", cdra_gym.ENV_IDS)
def test_every_reset_starts_whole_on_the_references_first_point(env_id):
    """Over many seeds (randomised payloads at inclined poses included): the end effector on the
    reference's first point and the chain whole, at every reset."""
    env = gym.make(env_id)
    for seed in range(12):
        _, info = env.reset(seed=seed)
        sim = env.unwrapped.sim
        ends = sim.pivot_positions()
        assert np.abs(ends[1:, 0] - ends[:-1, 1]).max() < 1e-9, f"{env_id} seed {seed}: the chain starts torn"
        first = env.unwrapped.reference[0]
        assert np.linalg.norm(info["ee_pos"] - first) < 1e-6, (
            f"{env_id} seed {seed}: starts {np.linalg.norm(info['ee_pos'] - first) * 1e3:.3f} mm off the reference"
        )


def _scribble(*values) -> None:
    """Write into every array of observations and info dicts, as careless code would."""
    for value in values:
        items = value.values() if isinstance(value, dict) else [value]
        for v in items:
            if isinstance(v, dict):
                _scribble(v)
            elif isinstance(v, np.ndarray) and v.flags.writeable:
                v[...] = ~v if v.dtype == np.bool_ else v + 1


@pytest.mark.parametrize("mode", ["rate", "acceleration", "position"])
def test_writing_into_obs_and_info_changes_neither_the_env_nor_its_pictures(mode):
    """obs and every info array are fresh copies (issue 23, item 3): an env whose outputs are
    scribbled on steps and renders bit for bit as one whose outputs are left alone."""
    envs = [gym.make("CDRA-Track-v0", duration=0.3, action_mode=mode, render_mode="rgb_array") for _ in range(2)]
    runs = []
    for scribbled, env in enumerate(envs):
        obs, info = env.reset(seed=4)
        record = [(obs.copy(), {k: np.copy(v) for k, v in info.items()})]
        if scribbled:
            _scribble(obs, info)
        frames = []
        for k in range(40):
            obs, r, _, _, info = env.step(np.full(3, 0.4 * np.sin(k / 6), dtype=np.float32))
            record.append((obs.copy(), {key: np.copy(v) for key, v in info.items()}))
            if scribbled:
                _scribble(obs, info)
            if k % 13 == 0:
                frames.append(env.render())
        runs.append((record, frames))
    (plain, plain_frames), (touched, touched_frames) = runs
    for (o1, i1), (o2, i2) in zip(plain, touched, strict=True):
        assert o1.tobytes() == o2.tobytes()
        assert all(np.asarray(i1[k]).tobytes() == np.asarray(i2[k]).tobytes() for k in i1)
    for f1, f2 in zip(plain_frames, touched_frames, strict=True):
        np.testing.assert_array_equal(f1, f2)


def test_a_field_fixed_in_params_is_not_drawn_by_a_randomized_preset():
    """Issue 23, item 4: the user's value stays (it was drawn over: stiffness 3464, payload 0.318 kg)."""
    from cdra_gym.envs.presets import WORLDS

    env = gym.make("CDRA-Circle-Randomized-v0", params={"cable_stiffness": 2e4, "payload_mass": 0}).unwrapped
    assert set(env.randomize) == set(WORLDS["Randomized"].randomize) - {"cable_stiffness", "payload_mass"}
    backlash = set()
    for seed in range(4):
        env.reset(seed=seed)
        assert (env.params.cable_stiffness, env.params.payload_mass) == (2e4, 0.0)
        backlash.add(env.params.backlash)
    assert len(backlash) == 4  # the fields the user left alone are still drawn
    vec = gym.make_vec(
        "CDRA-Circle-Randomized-v0", 2, vectorization_mode="vector_entry_point", params={"backlash": 0.5}
    )
    vec.reset(seed=0)
    assert all(e.params.backlash == 0.5 for e in vec.unwrapped.envs)


def test_an_armparams_instance_on_a_randomized_preset_is_refused_unless_every_draw_is_given():
    box = {"payload_mass": (0.1, 0.1), "cable_stiffness": (2e4, 2e4), "cable_damping": (1e2, 1e2), "backlash": (1, 1)}
    with pytest.raises(ValueError, match=r"params: an ArmParams instance .* CDRA-Track-Randomized-v0 draws backlash"):
        gym.make("CDRA-Track-Randomized-v0", params=cdra_gym.ArmParams(payload_mass=0.1))
    with pytest.raises(ValueError, match="draws backlash, cable_damping on every reset"):
        gym.make("CDRA-Track-Randomized-v0", params=cdra_gym.ArmParams(), randomize=dict(list(box.items())[:2]))
    env = gym.make("CDRA-Track-Randomized-v0", params=cdra_gym.ArmParams(), randomize=box).unwrapped
    env.reset(seed=0)
    assert (env.params.payload_mass, env.params.backlash) == (0.1, 1.0)


@pytest.mark.parametrize("kwargs", [{"task": "Circle", "world": "SoftCable"}, {"task": "Circle"}, {"world": "Nope"}])
def test_a_preset_id_refuses_another_task_or_world(kwargs):
    """Issue 23, item 4: CDRA-Rhombus-Horizontal-v0 with task='Circle', world='SoftCable' gave a
    vertical CircleEnv whose spec.id said Rhombus-Horizontal."""
    names = "|".join(f"{k}={v!r}" for k, v in kwargs.items())
    with pytest.raises(ValueError, match=rf"({names}).*CDRA-Rhombus-Horizontal-v0 sets its task and world"):
        gym.make("CDRA-Rhombus-Horizontal-v0", **kwargs)
    with pytest.raises(ValueError, match="CDRA-Rhombus-Horizontal-v0 sets its task and world"):
        gym.make_vec("CDRA-Rhombus-Horizontal-v0", 2, vectorization_mode="vector_entry_point", **kwargs)
    env = gym.make("CDRA-Rhombus-Horizontal-v0")
    assert type(env.unwrapped) is RhombusEnv and env.unwrapped.params.gravity == 0.0


def test_the_reference_cannot_be_written_through_the_env():
    """The step reads the episode's reference array itself: the env hands it out read-only."""
    env = gym.make("CDRA-Track-v0", duration=1.0)
    env.reset(seed=0)
    before = env.unwrapped.reference.copy()
    with pytest.raises(ValueError, match="read-only"):
        env.unwrapped.reference[5] += 1.0
    assert np.array_equal(env.unwrapped.reference, before)


def test_every_layer_reads_the_one_task_vocabulary():
    """The ids, the paper's tasks and the evaluation's tasks are generated from ``cdra_gym.tasks``."""
    from cdra_gym import ENV_IDS, evaluation, paper
    from cdra_gym.envs import presets
    from cdra_gym.tasks import EVALUATION_TASKS, HELDOUT, PAPER_TASKS, TASKS, task

    titles = [t.title for t in TASKS.values()]
    assert list(presets.TASKS) == titles
    assert set(ENV_IDS) == {presets.env_id(t, w) for t in titles for w in (None, *presets.WORLDS)}
    assert {type(gym.make(presets.env_id(t.title)).unwrapped).__name__ for t in TASKS.values()} == {
        t.env_class for t in TASKS.values()
    }
    assert tuple(paper.TASKS) == PAPER_TASKS
    assert evaluation.TASK_WORLDS.keys() == {
        name if w is None else f"{name}-{w.lower()}" for name in EVALUATION_TASKS for w in (None, *presets.WORLDS)
    }
    assert evaluation.task_env_id(HELDOUT) == "CDRA-Track-v0"
    with pytest.raises(ValueError, match="rhombus, circle, track"):
        task("square")


def test_the_env_takes_its_plant_as_an_argument():
    """``plant`` builds each episode's plant: the same task, observation and reward drive it, and a
    pymunk ArmSim built by the argument gives the env's own episode bit for bit."""
    from cdra_gym.physics import ArmSim

    built = []

    def plant(params, joint_angles, pulley_angles):
        sim = ArmSim(params, joint_angles=joint_angles, pulley_angles=pulley_angles)
        built.append(sim)
        return sim

    own, given = gym.make("CDRA-Circle-v0"), gym.make("CDRA-Circle-v0", plant=plant)
    rng = np.random.default_rng(0)
    for env in (own, given):
        env.reset(seed=0)
    for a in rng.uniform(-1, 1, (50, 3)):
        o1, r1, *_ = own.step(a)
        o2, r2, *_ = given.step(a)
        assert np.array_equal(o1, o2) and r1 == r2
    assert len(built) == 1 and given.unwrapped.sim is built[0]
    with pytest.raises(ValueError, match="plant must be None or a callable"):
        gym.make("CDRA-Circle-v0", plant="pymunk")
    with pytest.raises(ValueError, match="render_mode"):
        gym.make("CDRA-Circle-v0", plant=plant, render_mode="rgb_array")


def test_random_shapes_are_of_the_papers_kind_and_inside_the_workspace():
    from cdra_gym.envs.references import SHAPE_BOX, random_shape
    from cdra_gym.physics import reach_residuals

    start = forward_kinematics(np.zeros(3), cdra_gym.ArmParams()).reshape(2)
    for kind in ("polygon", "ellipse"):
        curve = random_shape(np.random.default_rng(5), kind=kind, duration=2.0)
        assert curve.shape == (401, 2)
        np.testing.assert_allclose(curve[0], start, atol=1e-12)  # from the paper's start point, and back
        np.testing.assert_allclose(curve[-1], start, atol=1e-9)
        assert reach_residuals(curve).max() <= 1e-6
        assert curve[:, 0].min() >= SHAPE_BOX[0][0] - 0.3 and curve[:, 0].max() <= start[0] + 1e-9
        env = gym.make("CDRA-Track-v0", reference=curve)  # the env's own workspace check passes
        env.close()
    speed = np.linalg.norm(np.diff(random_shape(np.random.default_rng(5), kind="polygon"), axis=0), axis=1)
    # constant speed, as the rhombus: every step but those that cut a vertex (at most 5 and the start)
    assert np.sum(np.abs(speed - np.median(speed)) > 1e-6 * np.median(speed)) <= 6
    a = random_shape(np.random.default_rng(7), duration=1.0)
    assert np.array_equal(a, random_shape(np.random.default_rng(7), duration=1.0))
    assert not np.array_equal(a, random_shape(np.random.default_rng(8), duration=1.0))
    with pytest.raises(ValueError, match="kind"):
        random_shape(np.random.default_rng(0), kind="square")
    with pytest.raises(ValueError, match="duration"):
        random_shape(np.random.default_rng(0), duration=0.0)


def test_the_track_env_draws_its_family_of_references():
    from cdra_gym.envs.references import random_reference, random_shape

    shapes = gym.make("CDRA-Track-v0", family="shapes", duration=1.0)
    for seed in (0, 5):
        _, info = shapes.reset(seed=seed)  # the reset's generator draws the shape, as random_shape from that seed
        assert np.array_equal(shapes.unwrapped.reference, random_shape(np.random.default_rng(seed), duration=1.0))
        np.testing.assert_allclose(info["ee_pos"], [1.6, 0.0], atol=1e-12)  # and the arm starts on it, stretched
    random = gym.make("CDRA-Track-v0", duration=1.0)
    random.reset(seed=5)
    assert np.array_equal(random.unwrapped.reference, random_reference(np.random.default_rng(5), duration=1.0))
    mixed = gym.make("CDRA-Track-v0", family="mixed", duration=1.0)
    kinds = []
    for seed in range(20):
        _, info = mixed.reset(seed=seed)
        kinds.append(bool(np.allclose(mixed.unwrapped.reference[-1], [1.6, 0.0], atol=1e-9)))  # a shape closes
        assert np.linalg.norm(info["ee_pos"] - mixed.unwrapped.reference[0]) < 1e-9
    assert 3 <= sum(kinds) <= 17, kinds  # both families, at even odds
    # shapes scale with the links; an arm whose joints cannot reach them is refused at construction
    small = gym.make("CDRA-Track-v0", family="shapes", duration=1.0, params={"link_length": 0.2})
    small.reset(seed=0)
    assert small.unwrapped.reference[:, 0].max() == pytest.approx(0.8)
    with pytest.raises(ValueError, match="family 'shapes'.*joint_limit 0.5"):
        gym.make("CDRA-Track-v0", family="shapes", params={"joint_limit": 0.5})
    with pytest.raises(ValueError, match="family 'mixed'.*joint_limit 0.5"):
        gym.make("CDRA-Track-v0", family="mixed", randomize={"joint_limit": (0.5, 1.0)})
    gym.make("CDRA-Track-v0", params={"joint_limit": 0.5})  # random curves fit any arm
    with pytest.raises(ValueError, match="family must be one of"):
        gym.make("CDRA-Track-v0", family="shape")
