"""The native vector env (cdra_gym.envs.vector) against single envs, bit for bit, and SB3 on it."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import cdra_gym

N = 3


def _kwargs(env_id: str) -> dict:
    # short random references, so that the run crosses several autoresets
    return {"duration": 0.25} if "Track" in env_id else {}


def _same(single: dict, batch: dict, k: int) -> bool:
    return set(single) <= set(batch) and all(
        np.asarray(single[key]).tobytes() == np.asarray(batch[key][k]).tobytes()
        and np.asarray(single[key]).dtype == np.asarray(batch[key][k]).dtype
        for key in single
    )


@pytest.mark.parametrize(
    "env_id, extra",
    [(i, {}) for i in cdra_gym.ENV_IDS] + [(i, {"family": "mixed"}) for i in cdra_gym.ENV_IDS if "Track" in i],
)
def test_every_arm_equals_a_single_env_bit_for_bit_through_autoresets(env_id, extra):
    """Arm i of a batch seeded s_i and a single env seeded s_i: the same observation, reward,
    flags and info at every step, through Gymnasium's next-step autoresets (and with the Track
    envs' mixed family of references, random curves and shapes)."""
    steps = 130 if "Track" in env_id else 60
    kwargs = {**_kwargs(env_id), **extra}
    vec = gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point", **kwargs)
    singles = [gym.make(env_id, **kwargs) for _ in range(N)]
    seeds = [3, 17, 40]
    obs, info = vec.reset(seed=seeds)
    for k, env in enumerate(singles):
        o, i = env.reset(seed=seeds[k])
        assert o.tobytes() == obs[k].tobytes() and _same(i, info, k)
    rng = np.random.default_rng(1)
    ended = [False] * N
    resets = 0
    for t in range(steps):
        actions = rng.uniform(-1.2, 1.2, (N, 3)).astype(np.float32)
        obs, reward, terminated, truncated, info = vec.step(actions)
        for k, env in enumerate(singles):
            if ended[k]:
                o, i = env.reset()
                r, term, trunc = 0.0, False, False
                resets += 1
            else:
                o, r, term, trunc, i = env.step(actions[k])
            ended[k] = term or trunc
            assert o.tobytes() == obs[k].tobytes(), f"{env_id} arm {k} step {t}: observation"
            assert r == reward[k] and term == terminated[k] and trunc == truncated[k], f"{env_id} arm {k} step {t}"
            assert _same(i, info, k), f"{env_id} arm {k} step {t}: info"
    if "Track" in env_id:
        assert resets >= N, "the run crossed no autoreset"


def test_each_arm_draws_its_own_plant_and_the_same_mode_options():
    vec = gym.make_vec("CDRA-Circle-Randomized-v0", num_envs=4, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    draws = {(e.params.payload_mass, e.params.cable_stiffness) for e in vec.unwrapped.envs}
    assert len(draws) == 4
    assert gym.make_vec("CDRA-Circle-v0", num_envs=2).__class__.__name__ == "CDRAVectorEnv"


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.DISABLED])
def test_the_other_autoreset_modes(mode):
    vec = gym.make_vec(
        "CDRA-Track-v0", num_envs=2, vectorization_mode="vector_entry_point", duration=0.05, autoreset_mode=mode
    )
    single = gym.make("CDRA-Track-v0", duration=0.05)
    vec.reset(seed=[5, 6])
    single.reset(seed=5)
    a = np.full((2, 3), 0.3, dtype=np.float32)
    for _ in range(10):
        o, r, term, trunc, info = single.step(a[0])
        if mode is AutoresetMode.DISABLED:
            vo, vr, vterm, vtrunc, vinfo = vec.step(a)
            assert vo[0].tobytes() == o.tobytes()
            if vtrunc.any():
                with pytest.raises(RuntimeError, match="reset"):
                    vec.step(a)
                vo, _ = vec.reset(options={"reset_mask": vtrunc})
        else:
            vo, vr, vterm, vtrunc, vinfo = vec.step(a)
            if trunc:
                assert vtrunc[0] and vinfo["final_obs"][0].tobytes() == o.tobytes()
                o, _ = single.reset()
            assert vo[0].tobytes() == o.tobytes()
        if trunc and mode is AutoresetMode.DISABLED:
            o, _ = single.reset()
            assert vo[0].tobytes() == o.tobytes()


def test_bad_actions_are_refused_naming_the_arm():
    vec = gym.make_vec("CDRA-Rhombus-v0", num_envs=2, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros(3))
    bad = np.zeros((2, 3))
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="arm 1"):
        vec.step(bad)
    obs, *_ = vec.step(np.zeros((2, 3)))  # nothing was stepped by the refused call
    assert np.all(np.isfinite(obs))


def test_render_draws_the_first_arm():
    vec = gym.make_vec("CDRA-Circle-v0", num_envs=2, vectorization_mode="vector_entry_point", render_mode="rgb_array")
    vec.reset(seed=0)
    vec.step(np.zeros((2, 3)))
    frame = vec.render()
    assert frame.ndim == 3 and frame.shape[2] == 3


def test_sb3_trains_on_the_batch():
    from stable_baselines3 import PPO

    from cdra_gym.envs.sb3 import CDRAVecEnv

    env = CDRAVecEnv("CDRA-Track-v0", num_envs=4, seed=0, duration=0.1, info_keys=("tracking_error",))
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=1, seed=0)
    model.learn(256)
    obs = env.reset()
    obs, reward, dones, infos = env.step(np.zeros((4, 3), dtype=np.float32))
    assert obs.shape == (4, 41) and reward.shape == (4,) and "tracking_error" in infos[0]
    for _ in range(25):
        obs, reward, dones, infos = env.step(np.zeros((4, 3), dtype=np.float32))
        if dones.any():
            i = int(np.flatnonzero(dones)[0])
            assert infos[i]["TimeLimit.truncated"] and infos[i]["terminal_observation"].shape == (41,)
            break
    else:
        pytest.fail("no episode ended")


def test_arm_batch_moves_each_arm_as_an_armsim_alone():
    """cdra_gym.physics.ArmBatch: arm i, with its own parameters and start, bit for bit an ArmSim
    built alone with the same arguments, through stops and slip."""
    from cdra_gym.physics import ArmBatch, ArmParams, ArmSim, pulley_targets

    params = [
        ArmParams(),
        ArmParams(payload_mass=0.4, cable_stiffness=1e3, cable_damping=10.0),
        ArmParams(gravity=0.0, backlash=1.0),
        ArmParams(cable_stiffness=50.0, cable_damping=0.05),
    ]
    q0 = np.array([[0.0, 0.0, 0.0], [0.4, -0.3, 0.5], [-0.2, 0.6, 0.1], [0.1, 0.1, -0.4]])
    batch = ArmBatch(params, joint_angles=q0)
    alone = [ArmSim(p, joint_angles=q) for p, q in zip(params, q0, strict=True)]
    rng = np.random.default_rng(4)
    for t in range(300):
        a = rng.choice([-1.0, 1.0], (4, 3)) if t % 100 < 50 else rng.uniform(-1, 1, (4, 3))
        targets = np.array(
            [pulley_targets(a[i], "rate", s.state().pulley_angles, np.zeros(3), s.params) for i, s in enumerate(alone)]
        )
        batch.step(targets)
        for i, sim in enumerate(alone):
            s = sim.step(targets[i])
            b = batch.state(i)
            assert all(
                np.asarray(getattr(s, f)).tobytes() == np.asarray(getattr(b, f)).tobytes()
                for f in s.__dataclass_fields__
            )
            assert batch.ee_pos[i].tobytes() == s.ee_pos.tobytes()
            assert batch.joint_angles[i].tobytes() == s.joint_angles.tobytes()
            assert batch.cable_tension[i].tobytes() == s.cable_tension.tobytes()
    with pytest.raises(ValueError, match="shape"):
        batch.step(np.zeros(3))


@pytest.mark.parametrize("env_id", ["CDRA-Rhombus-v0", "CDRA-Circle-Randomized-v0"])
def test_arms_reset_one_at_a_time_still_equal_single_envs(env_id):
    """Arms that share a pymunk space, reset at different steps (the first, then the last, then the
    middle one): every arm still equals its single env bit for bit (the shared space keeps each
    arm's constraints in order when another arm leaves it)."""
    vec = gym.make_vec(
        env_id, num_envs=N, vectorization_mode="vector_entry_point", autoreset_mode=AutoresetMode.DISABLED
    )
    singles = [gym.make(env_id) for _ in range(N)]
    vec.reset(seed=[1, 2, 3])
    for k, env in enumerate(singles):
        env.reset(seed=k + 1)
    rng = np.random.default_rng(7)
    resets = {15: 0, 30: N - 1, 45: 1}
    for t in range(60):
        if t in resets:
            mask = np.zeros(N, dtype=np.bool_)
            mask[resets[t]] = True
            obs, _ = vec.reset(options={"reset_mask": mask})
            o, _ = singles[resets[t]].reset()
            assert o.tobytes() == obs[resets[t]].tobytes()
        actions = rng.uniform(-1, 1, (N, 3)).astype(np.float32)
        obs, reward, _, _, info = vec.step(actions)
        for k, env in enumerate(singles):
            o, r, _, _, i = env.step(actions[k])
            assert o.tobytes() == obs[k].tobytes() and r == reward[k] and _same(i, info, k), f"arm {k} step {t}"


def _arrays(value, path="") -> list[tuple[str, np.ndarray]]:
    """Every array in a step's outputs, nested info dicts included, by its path."""
    if isinstance(value, np.ndarray):
        return [(path, value)]
    if isinstance(value, dict):
        return [item for k, v in value.items() for item in _arrays(v, f"{path}[{k!r}]")]
    if isinstance(value, (list, tuple)):
        return [item for k, v in enumerate(value) for item in _arrays(v, f"{path}[{k}]")]
    return []


def _scribble(outputs) -> None:
    for _, v in _arrays(outputs):
        if v.flags.writeable:
            v[...] = ~v if v.dtype == np.bool_ else v + 1


def _assert_fresh(outputs, internals: dict[str, np.ndarray]) -> None:
    """No two arrays of the outputs share memory, and none shares memory with the env's own."""
    arrays = _arrays(outputs)
    for i, (name, a) in enumerate(arrays):
        for other, b in arrays[i + 1 :]:
            assert not np.shares_memory(a, b), f"{name} and {other} share memory"
        for other, b in internals.items():
            assert not np.shares_memory(a, b), f"{name} shares memory with the env's {other}"


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_writing_into_the_batchs_outputs_changes_nothing(mode):
    """obs, rewards, flags and every info array of the batch are fresh (issue 23, item 3): no two
    share memory (each "_key" mask its own), none is the env's state, and a batch whose outputs are
    scribbled on steps bit for bit as one left alone, through the autoresets of every mode."""
    vecs = [
        gym.make_vec(
            "CDRA-Track-v0", num_envs=2, vectorization_mode="vector_entry_point", duration=0.05, autoreset_mode=mode
        )
        for _ in range(2)
    ]
    runs = []
    for scribbled, vec in enumerate(vecs):
        base = vec.unwrapped
        internals = {k: v for k, v in vars(base).items() if isinstance(v, np.ndarray)}
        out = vec.reset(seed=[5, 6])
        record = [pickle.dumps(out)]
        for k in range(25):
            _assert_fresh(out, internals)
            if scribbled:
                _scribble(out)
            if mode is AutoresetMode.DISABLED and base._trunc.any():
                out = vec.reset(options={"reset_mask": base._trunc.copy()})
            else:
                out = vec.step(np.full((2, 3), 0.5 * np.sin(k / 4), dtype=np.float32))
            record.append(pickle.dumps(out))
        runs.append(record)
    assert runs[0] == runs[1]


def test_writing_into_the_sb3_adapters_outputs_changes_nothing():
    from cdra_gym.envs.sb3 import CDRAVecEnv

    keys = ("ee_pos", "pulley_angles", "joint_on_stop")
    envs = [CDRAVecEnv("CDRA-Track-v0", num_envs=2, seed=3, duration=0.05, info_keys=keys) for _ in range(2)]
    runs = []
    for scribbled, env in enumerate(envs):
        internals = {k: v for k, v in vars(env.vec).items() if isinstance(v, np.ndarray)}
        out = env.reset()
        record = [pickle.dumps(out)]
        for k in range(25):
            _assert_fresh(out, internals)
            if scribbled:
                _scribble(out)
            out = env.step(np.full((2, 3), 0.5 * np.sin(k / 4), dtype=np.float32))
            record.append(pickle.dumps(out))
        runs.append(record)
    assert runs[0] == runs[1]
