"""The rigid-chain surrogate (agents.surrogates.ChainSurrogate) and its identification
(agents.sysid.chain): checked against the pymunk plant at the defaults and far from them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.surrogates import ChainSurrogate, load_surrogate, save_surrogate
from agents.sysid.chain import chain_free_run, fit_chain, free_samples
from agents.sysid.data import ChirpConfig, generate
from agents.sysid.deadband import state_records
from cdra_gym.physics import JOINTS, ArmParams

HORIZONTAL = ArmParams(gravity=0.0)
FAR = ArmParams(gravity=0.0, payload_mass=0.1, joint_damping=0.05, link_width=0.1)
DATA = ChirpConfig(n_records=3, record_duration=6.0)  # "auto": the acceleration hold without gravity


@pytest.fixture(scope="module")
def records() -> dict[str, list]:
    return {
        name: state_records(generate(DATA, params, seed=5, progress=False))
        for name, params in (("defaults", HORIZONTAL), ("far", FAR))
    }


def test_chain_with_the_plants_own_ratios_follows_the_plant(records):
    # written from the equations of motion, not from the simulator: a free run over whole 6 s
    # records from rest stays within centimetres of pymunk (measured RMS 16 mm at the defaults, 22 mm
    # with a payload as heavy as a link, 25 times the joint friction and wider links)
    for name, params in (("defaults", HORIZONTAL), ("far", FAR)):
        model = ChainSurrogate.for_params(ChainSurrogate.physical_parameters(params), params)
        recs = records[name]
        err = chain_free_run(model, recs) - np.vstack([r[1][1:] for r in recs])
        spread = np.vstack([r[1] for r in recs]).std(axis=0)
        assert np.sqrt(np.mean(err**2)) < 0.03, name
        assert np.sqrt(np.mean(err**2)) < 0.1 * spread.min(), name


def test_identification_recovers_the_plants_ratios(records):
    for name, params in (("defaults", HORIZONTAL), ("far", FAR)):
        model, info = fit_chain(params, records[name][:2])
        truth = ChainSurrogate.physical_parameters(params)
        assert info["fitted"]["inertia"] == pytest.approx(truth["inertia"], rel=0.1), name
        assert info["fitted"]["payload"] == pytest.approx(truth["payload"], abs=0.05 + 0.05 * truth["payload"]), name
        assert info["fitted"]["damping"] == pytest.approx(truth["damping"], rel=0.15, abs=0.02), name
        assert info["free_samples"] > 500 and info["residual_rms"] < 0.2 * info["known_rms"]
        # the identified model free-runs the record it never saw
        err = chain_free_run(model, records[name][2:]) - records[name][2][1][1:]
        assert np.sqrt(np.mean(err**2)) < 0.03, name


def test_contacts_hold_the_deadbands_and_the_stops_and_energy_never_rises():
    p = HORIZONTAL
    m = ChainSurrogate.for_params({"inertia": 0.085, "payload": 0.5, "damping": 0.1}, p)
    rng = np.random.default_rng(0)
    # a random walk of the pulleys within +-0.7 rad: each pair of cable ranges leaves a joint angle
    # inside its stops (|u_i - u_j| < backlash + joint_limit), so every contact can hold
    u_seq = np.clip(np.cumsum(rng.normal(0, 0.05, (600, 3)), axis=0), -0.7, 0.7)
    xs = m.simulate(np.zeros(6), u_seq, states=True)
    phi = xs[:, :3]
    # the contacts hold to within the sequential impulses' convergence (measured 4e-6 rad)
    assert np.all(np.abs(phi - u_seq) <= p.backlash / 2 + 1e-5)
    assert np.all(np.abs(phi @ JOINTS.T) <= p.joint_limit + 1e-5)
    # pulleys held: with the links thrown inside their deadbands, the chain's kinetic energy only falls
    x = np.array([0.0, 0.0, 0.0, 3.0, -4.0, 5.0])
    u_hold = np.zeros(3)
    energy = []
    for _ in range(400):
        phi, w = x[:3], x[3:]
        energy.append(0.5 * w @ m.mass_matrix(phi) @ w)
        x = m.step(x, u_hold)
    assert np.all(np.diff(energy) <= 1e-9 * energy[0]) and energy[-1] < 0.5 * energy[0]


def test_chain_batches_save_load_and_errors(tmp_path, records):
    m = ChainSurrogate.for_params(ChainSurrogate.physical_parameters(HORIZONTAL), HORIZONTAL)
    recs = records["defaults"]
    one = [m.simulate(r[2][0], r[0][1:]) for r in recs]
    batch = m.simulate(np.array([r[2][0] for r in recs]), np.array([r[0][1:] for r in recs]))
    np.testing.assert_allclose(batch, np.array(one), atol=1e-12)
    save_surrogate(m, tmp_path / "chain.pt", {"arm_params": HORIZONTAL.to_dict()})
    back = load_surrogate(tmp_path / "chain.pt", kind="chain", params=HORIZONTAL)
    x, u = np.array([0.1, 0.2, -0.1, 1.0, -1.0, 0.5]), np.array([0.4, 0.5, 0.2])
    np.testing.assert_array_equal(back.step(x, u), m.step(x, u))
    assert json.loads((tmp_path / "chain.json").read_text())["kind"] == "chain"
    for bad in ({"inertia": 0.0, "payload": 0.0, "damping": 0.0}, {"inertia": 0.1, "payload": -1, "damping": 0.0}):
        with pytest.raises(ValueError, match="chain"):
            ChainSurrogate.for_params(bad, HORIZONTAL)
    with pytest.raises(ValueError, match="x must"):
        m.step(np.full(6, np.nan), u)
    with pytest.raises(ValueError, match="u must"):
        m.step(x, np.zeros(2))
    with pytest.raises(ValueError, match="u_seq"):
        m.simulate(x, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="cannot identify"):
        fit_chain(HORIZONTAL, [(r[0][:3], r[1][:3], r[2][:3]) for r in recs])
    assert len(free_samples(recs, HORIZONTAL)[0]) > 0
