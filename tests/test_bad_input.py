"""Careless and hostile input to the envs and the NN-MPC command: the right state or a clear error.

Each test stands for one fault that once passed silently or crashed deep inside (a clipped
observation, an accepted unreachable reference, an IndexError, an unpicklable env...).
"""

from __future__ import annotations

import json
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import cdra_gym  # noqa: F401  (registers the envs)
from cdra_gym.envs import references as refs
from cdra_gym.envs.cdra_env import observation_layout
from cdra_gym.physics import ArmParams, forward_kinematics, reach_residuals


# ---------------------------------------------------------------------------- randomised bounds
def _drive(env: gym.Env, action: np.ndarray, steps: int) -> tuple[np.ndarray, dict]:
    obs, info = env.reset(seed=0)
    for _ in range(steps):
        obs, _, _, _, info = env.step(action)
    return obs, info


def test_a_randomised_joint_limit_is_observed_not_clipped():
    env = gym.make("CDRA-Track-v0", randomize={"joint_limit": (1.3, 1.5)})
    lay = observation_layout(env.unwrapped.preview_length)
    obs, info = _drive(env, np.ones(3), 300)  # every pulley one way: the joints go onto their stops
    assert np.max(np.abs(info["joint_angles"])) > 1.2  # beyond the default limit of pi/3
    assert env.observation_space.contains(obs)
    np.testing.assert_allclose(obs[lay["joint_angles"]], info["joint_angles"], atol=1e-6)


@pytest.mark.parametrize("field", ["pulley_rate_limit", "pulley_range"])
def test_a_randomised_pulley_bound_is_observed_not_clipped(field):
    box = {"pulley_rate_limit": (0.3, 0.4), "pulley_range": (3.5, 4.0)}[field]
    env = gym.make("CDRA-Track-v0", randomize={field: box}, action_mode="position")
    lay = observation_layout(env.unwrapped.preview_length)
    obs, info = _drive(env, np.ones(3), 60)
    speed = env.unwrapped._pulley_speed
    assert env.observation_space.contains(obs)
    np.testing.assert_allclose(obs[lay["pulley_angles"]], info["pulley_angles"], rtol=1e-6)
    np.testing.assert_allclose(obs[lay["pulley_speeds"]], speed, rtol=1e-6)
    if field == "pulley_range":
        assert info["pulley_angles"].max() > math.pi  # the default bound would have clipped it
    else:
        assert env.observation_space.high[lay["pulley_speeds"]].min() >= 0.4 / 0.005 - 1e-3


def test_without_randomize_the_observation_space_is_unchanged():
    # the shipped RL checkpoints were trained on these bounds: they must not move
    env = gym.make("CDRA-Track-v0")
    high = env.observation_space.high
    lay = observation_layout(10)
    assert high[0] == np.float32(2.5) and high[4] == np.float32(5.0)
    assert high[lay["pulley_speeds"]][0] == np.float32(ArmParams().pulley_max_speed)
    assert high[lay["deflection"]][0] == np.float32(2 * np.pi + 0.1)


@pytest.mark.parametrize(
    "randomize, match",
    [
        ([("payload_mass", 0.0, 1.0)], "randomize must be a dict"),
        ({"control_dt": (0.004, 0.006)}, "control_dt cannot be randomised"),
        ({"substeps": (2, 4)}, "substeps cannot be randomised"),
        ({"payload_mass": (0.0, 0.1, 0.2)}, "third entry must be one of"),
        ({"payload_mass": (0.0, 0.1, 0.2, 0.3)}, r"\(low, high\) pair"),
        ({"payload_mass": (0.5, 0.1)}, "low <= high"),
        ({"nope": (0.0, 1.0)}, "unknown ArmParams field"),
    ],
)
def test_bad_randomize_raises_a_clear_error(randomize, match):
    with pytest.raises(ValueError, match=match):
        gym.make("CDRA-Track-v0", randomize=randomize)


# ---------------------------------------------------------------------------- references
def test_an_unreachable_later_reference_point_raises_at_reset_naming_it():
    env = gym.make("CDRA-Track-v0", reference=np.array([[1.6, 0.0], [5.0, 5.0], [5.0, 5.0]]))
    with pytest.raises(ValueError, match=r"reference point 1 \[5.0, 5.0\] is outside the workspace"):
        env.reset()


def test_the_paper_references_are_reachable_everywhere():
    # the rhombus vertex (1.2, 0) lies on the workspace boundary: the check must still accept it
    for ref in (refs.rhombus(), refs.circle()):
        assert reach_residuals(ref).max() < 1e-6
        env = gym.make("CDRA-Track-v0", reference=ref)
        env.reset()
        env.close()
    out = np.array([[1.2, 0.0], [1.19, 0.0]])  # just inside the boundary point, then 10 mm beyond it
    res = reach_residuals(out)
    assert res[0] < 1e-6 and 9e-3 < res[1] < 1.1e-2


def test_a_randomised_joint_limit_rechecks_a_fixed_reference():
    ref = refs.rhombus()  # its vertex (1.2, 0) needs every joint at pi/3
    env = gym.make("CDRA-Track-v0", reference=ref, randomize={"joint_limit": (0.8, 0.9)})
    with pytest.raises(ValueError, match="outside the workspace"):
        env.reset(seed=0)


def _short_reference(n: int) -> np.ndarray:
    q = np.linspace(0.0, 0.05, n)[:, None] * np.ones(3)
    return forward_kinematics(q)


def test_stepping_after_truncation_raises_until_reset():
    env = gym.make("CDRA-Track-v0", reference=_short_reference(3))
    env.reset()
    truncated = [env.step(np.zeros(3))[3] for _ in range(2)]
    assert truncated == [False, True]
    with pytest.raises(RuntimeError, match="truncated at step 2.*call reset"):
        env.step(np.zeros(3))
    env.reset()
    env.step(np.zeros(3))  # a reset starts a new episode


def test_a_random_reference_shorter_than_one_step_raises():
    with pytest.raises(ValueError, match="at least one control step"):
        gym.make("CDRA-Track-v0", duration=1e-9)
    with pytest.raises(ValueError, match="at least one control step"):
        gym.make("CDRA-Track-v0", duration=0.004, params={"control_dt": 0.01})
    env = gym.make("CDRA-Track-v0", duration=0.005)
    env.reset(seed=0)
    assert env.step(np.zeros(3))[3]  # one step, then truncated


# ---------------------------------------------------------------------------- pickling, params
def test_env_pickles_after_render_and_renders_again():
    env = gym.make("CDRA-Rhombus-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.full(3, 0.5))
    frame = env.render()
    copy = pickle.loads(pickle.dumps(env))
    assert env.unwrapped._renderer is not None  # the original keeps its window
    np.testing.assert_array_equal(copy.render(), frame)
    a, b = env.step(np.ones(3)), copy.step(np.ones(3))
    np.testing.assert_array_equal(a[0], b[0])
    env.close()
    copy.close()


def test_numpy_scalar_params_are_accepted_as_plain_numbers():
    p = ArmParams.from_any(
        {"payload_mass": np.float32(0.25), "substeps": np.int64(3), "gravity": np.float64(0.0), "backlash": np.int32(1)}
    )
    assert type(p.payload_mass) is float and p.payload_mass == pytest.approx(0.25)
    assert type(p.substeps) is int and p.substeps == 3
    json.dumps(p.to_dict())  # plain numbers: JSON-ready
    assert ArmParams(payload_mass=np.float32(0.5)) == ArmParams(payload_mass=0.5)
    with pytest.raises(ValueError, match="substeps must be a positive integer"):
        ArmParams(substeps=np.float64(3.0))
    with pytest.raises(ValueError, match="must be a number"):
        ArmParams(gravity=np.bool_(True))
    env = gym.make("CDRA-Circle-v0", params={"payload_mass": np.float32(0.1)})
    env.reset(seed=0)


# ---------------------------------------------------------------------------- the NN-MPC command
def _nn_mpc_main(argv: list[str]) -> int:
    from agents.nn_mpc.cli import main

    return main(argv)


def test_nn_mpc_cli_refuses_zero_steps(capsys):
    with pytest.raises(SystemExit) as exit_:
        _nn_mpc_main(["--task", "circle", "--steps", "0", "--out", "unused"])
    assert exit_.value.code == 2
    assert "--steps: must be >= 1" in capsys.readouterr().err


def test_nn_mpc_cli_refuses_an_out_file_before_the_run(tmp_path, capsys, monkeypatch):
    import agents.nn_mpc.cli as cli

    monkeypatch.setattr(cli, "run", lambda *a, **k: pytest.fail("the run started before --out was checked"))
    target = tmp_path / "a_file"
    target.write_text("keep me")
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--task", "circle", "--steps", "2", "--out", str(target)])
    assert exit_.value.code == 2
    assert "exists and is not a directory" in capsys.readouterr().err
    assert target.read_text() == "keep me"


def test_nn_mpc_cli_takes_integer_params_and_a_dynamic_surrogate_path(tmp_path, capsys):
    from agents.surrogates import DEFAULT_FILES

    out = tmp_path / "run"
    argv = ["--task", "circle", "--steps", "2", "--param", "substeps=3", "--param", "payload_mass=0"]
    argv += ["--surrogate", str(DEFAULT_FILES["dynamic"]), "--out", str(out)]
    assert _nn_mpc_main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 2 and metrics["surrogate_path"] == str(DEFAULT_FILES["dynamic"])


def test_nn_mpc_agent_loads_a_dynamic_surrogate_by_path():
    import agents
    from agents.surrogates import DEFAULT_FILES

    agent = agents.make("nn-mpc", surrogate=str(DEFAULT_FILES["dynamic"]))
    env = gym.make("CDRA-Circle-v0")
    obs, info = env.reset(seed=0)
    agent.reset(env)
    assert agent.surrogate.kind == "dynamic"
    assert env.action_space.contains(agent.act(obs, info).astype(np.float32))


# ---------------------------------------------------------------------------- issue 23, item 9
def test_too_many_substeps_are_refused_naming_substeps_not_the_cable():
    from cdra_gym.physics.params import MAX_PYMUNK_STEPS

    for make in (
        lambda: ArmParams(substeps=MAX_PYMUNK_STEPS + 1),
        lambda: gym.make("CDRA-Rhombus-v0", params={"substeps": 1001}),
    ):
        with pytest.raises(ValueError, match=r"ArmParams.substeps must be at most 1000") as err:
            make()
        assert "cable" not in str(err.value)
    assert ArmParams(substeps=MAX_PYMUNK_STEPS).pymunk_steps == MAX_PYMUNK_STEPS


@pytest.mark.parametrize("env_id", ["CDRA-Track-v0", "CDRA-Track-Randomized-v0", "CDRA-Track-Horizontal-v0"])
@pytest.mark.parametrize("randomize", [[("payload_mass", 0.0, 1.0)], "payload_mass", 3.0])
def test_a_randomize_that_is_not_a_dict_is_refused_alike_on_every_id(env_id, randomize):
    with pytest.raises(ValueError, match="randomize must be a dict"):
        gym.make(env_id, randomize=randomize)


def _actions(shape):
    masked = np.ma.masked_array(np.zeros(shape), mask=np.zeros(shape, dtype=bool))
    masked[..., 1] = np.ma.masked
    return [
        (np.full(shape, 0.5 + 0.5j), "real"),
        (np.full(shape, 0.5 + 0j), "real"),  # a zero imaginary part is still a complex action
        ([[0.1 + 1j] * 3] * shape[0] if len(shape) == 2 else [0.1 + 1j, 0.0, 0.0], "real"),
        (masked, "masked"),
        (np.array(["0.1", "x", "0"] * (shape[0] if len(shape) == 2 else 1)).reshape(shape), "numbers"),
        (np.full(shape, None), "finite"),  # None converts to NaN
    ]


@pytest.mark.parametrize("case", range(6))
def test_complex_masked_and_non_numeric_actions_are_refused(case):
    """The imaginary part and the mask were dropped without a word; the env steps on nothing."""
    env = gym.make("CDRA-Rhombus-v0").unwrapped
    env.reset(seed=0)
    action, match = _actions((3,))[case]
    with pytest.raises(ValueError, match=rf"action .*{match}"):
        env.step(action)
    assert env.t == 0
    vec = gym.make_vec("CDRA-Rhombus-v0", num_envs=2, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    actions, match = _actions((2, 3))[case]
    with pytest.raises(ValueError, match=rf"actions .*{match}"):
        vec.step(actions)
    assert vec.unwrapped.envs[0].t == 0


def test_a_masked_array_with_nothing_masked_and_a_list_are_plain_actions():
    env = gym.make("CDRA-Rhombus-v0").unwrapped
    results = []
    for action in (np.array([0.3, -0.2, 0.1]), np.ma.masked_array([0.3, -0.2, 0.1]), [0.3, -0.2, 0.1]):
        env.reset(seed=0)
        results.append(env.step(action)[0].tobytes())
    assert len(set(results)) == 1


def test_the_sb3_adapter_refuses_a_complex_action():
    from cdra_gym.envs.sb3 import CDRAVecEnv

    env = CDRAVecEnv("CDRA-Rhombus-v0", num_envs=2, seed=0)
    env.reset()
    with pytest.raises(ValueError, match="actions .*real"):
        env.step(np.full((2, 3), 0.5 + 0.5j))


@pytest.mark.parametrize("options", [{"reference": np.zeros((10, 2))}, {"seed": 3}, {"reset_mask": [True]}])
def test_reset_refuses_options_it_does_not_take(options):
    env = gym.make("CDRA-Track-v0").unwrapped
    with pytest.raises(ValueError, match=rf"options.*{next(iter(options))}"):
        env.reset(seed=0, options=options)
    for empty in (None, {}):
        env.reset(seed=0, options=empty)
    vec = gym.make_vec("CDRA-Track-v0", num_envs=2, vectorization_mode="vector_entry_point")
    bad = {k: v for k, v in options.items() if k != "reset_mask"} or {"reset_masks": [True, True]}
    with pytest.raises(ValueError, match=rf"options.*reset_mask.*{next(iter(bad))}"):
        vec.reset(seed=0, options=bad)
