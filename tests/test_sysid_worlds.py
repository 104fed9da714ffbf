"""System identification in other worlds: --params, the excitation of both deadband edges, the
deadband state-space surrogate (file format, Jacobians) and a tiny horizontal-world run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.surrogates import DeadbandSurrogate, MapMinMax, TanhNet, load_surrogate, save_surrogate
from agents.sysid.cli import parse_args, parse_params
from agents.sysid.data import ChirpConfig, edge_sides, generate, hold_side, smooth_steps
from cdra_gym.physics import ArmParams

HORIZONTAL = ArmParams(gravity=0.0)


def test_params_parsing_and_errors(capsys):
    assert parse_params(None) == ArmParams()
    assert parse_params('{"gravity": 0}') == HORIZONTAL
    for bad, word in (("{gravity: 0}", "JSON"), ("[1, 2]", "object"), ('{"gravty": 0}', "gravty")):
        with pytest.raises(ValueError, match=word):
            parse_params(bad)
    with pytest.raises(ValueError, match="gravity"):
        parse_params('{"gravity": -1}')
    with pytest.raises(SystemExit):
        parse_args(["--out", "x", "--params", '{"nope": 1}'])
    assert "--params" in capsys.readouterr().err
    assert parse_args(["--out", "x"]).world == "paper"
    assert parse_args(["--out", "x", "--params", '{"gravity": 0}']).world == "custom"


def test_hold_side_follows_gravity_and_edges_switch_with_hysteresis():
    assert hold_side(ChirpConfig(), ArmParams()) == "load"
    assert hold_side(ChirpConfig(), HORIZONTAL) == "acceleration"
    assert hold_side(ChirpConfig(hold="feedback"), ArmParams()) == "feedback"
    with pytest.raises(ValueError, match="hold"):
        ChirpConfig(hold="sideways")
    sig = np.concatenate([np.linspace(0, 1, 50), np.linspace(1, 0.99, 5), np.linspace(0.99, -1, 50)])[:, None]
    sides = edge_sides(sig, 0.05)
    assert sides[0, 0] == 1 and sides[-1, 0] == -1
    assert np.count_nonzero(np.diff(sides[:, 0])) == 1  # the 0.01 dip is inside the hysteresis
    smooth = smooth_steps(sides, 10)
    assert np.all(np.abs(np.diff(smooth[:, 0])) < 0.4) and smooth[-1, 0] == pytest.approx(-1)


def test_horizontal_excitation_engages_both_edges_of_every_deadband():
    ds = generate(ChirpConfig(n_records=2, record_duration=4.0), HORIZONTAL, seed=0, progress=False)
    t = ds.extra["cable_tension"]
    assert np.all(np.mean(t > 1e-6, axis=0) > 0.02), "each cable engages the edge below its pulley"
    assert np.all(np.mean(t < -1e-6, axis=0) > 0.02), "each cable engages the edge above its pulley"
    stops = np.any(np.abs(ds.extra["joint_angles"]) > HORIZONTAL.joint_limit - 1e-3, axis=1)
    assert stops.mean() < 0.15


def random_deadband(rng: np.random.Generator, hidden: int = 6) -> DeadbandSurrogate:
    net = TanhNet(
        rng.normal(size=(hidden, 9)),
        rng.normal(size=hidden),
        0.3 * rng.normal(size=(3, hidden)),
        0.1 * rng.normal(size=3),
        MapMinMax(-np.full(9, 2.0), np.full(9, 2.0)),
        MapMinMax(-np.full(3, 0.5), np.full(3, 0.5)),
    )
    return DeadbandSurrogate.for_params(net, HORIZONTAL)


def test_deadband_jacobians_match_finite_differences():
    rng = np.random.default_rng(3)
    m = random_deadband(rng)
    checked = 0
    for _ in range(20):
        phi = rng.uniform(-0.4, 0.4, 3)
        x = np.concatenate([phi, rng.uniform(-3, 3, 3)])
        u = phi + rng.uniform(-0.7, 0.7, 3)  # some links free, some on an edge
        a_mat, b_mat = m.jacobians(x, u)
        h = 1e-6
        fa = np.array([(m.step(x + h * e, u) - m.step(x - h * e, u)) / (2 * h) for e in np.eye(6)]).T
        fb = np.array([(m.step(x, u + h * e) - m.step(x, u - h * e)) / (2 * h) for e in np.eye(3)]).T
        np.testing.assert_allclose(a_mat, fa, atol=1e-5)
        np.testing.assert_allclose(b_mat, fb, atol=1e-5)
        checked += 1
    assert checked == 20
    # the horizon sensitivities against finite differences of the free run
    x0 = np.array([0.1, -0.2, 0.3, 0.5, 0.0, -0.5])
    u_seq = np.array([0.6, 0.3, 0.8]) + 0.3 * np.sin(np.arange(12) / 3.0)[:, None]
    ys, jac = m.linearise(x0, u_seq)
    np.testing.assert_allclose(ys, m.simulate(x0, u_seq))
    h = 1e-6
    for j in (0, 5, 11):
        for i in range(3):
            du = np.zeros_like(u_seq)
            du[j, i] = h
            fd = (m.simulate(x0, u_seq + du) - m.simulate(x0, u_seq - du)) / (2 * h)
            np.testing.assert_allclose(jac[:, :, j, i], fd, atol=1e-5)
    assert np.all(jac[:5, :, 5:] == 0)  # causal


def test_deadband_play_operator_keeps_links_within_the_backlash():
    m = random_deadband(np.random.default_rng(1))
    u_seq = 0.8 * np.sin(np.arange(400) / 20.0)[:, None] * np.array([1.0, -0.5, 0.7])
    xs = m.simulate(m.initial_state(np.zeros(3)), u_seq + HORIZONTAL.backlash / 2, states=True)
    gap = xs[:, :3] - (u_seq + HORIZONTAL.backlash / 2)
    assert np.all(np.abs(gap) <= HORIZONTAL.backlash / 2 + HORIZONTAL.joint_limit)
    assert np.all(np.isfinite(xs))


def test_deadband_save_load_roundtrip(tmp_path):
    m = random_deadband(np.random.default_rng(2))
    save_surrogate(m, tmp_path / "db.pt", {"arm_params": HORIZONTAL.to_dict()})
    back = load_surrogate(tmp_path / "db.pt", kind="deadband", params=HORIZONTAL)
    assert isinstance(back, DeadbandSurrogate) and back.backlash == HORIZONTAL.backlash
    assert json.loads((tmp_path / "db.json").read_text())["arm_params"]["gravity"] == 0.0
    x, u = np.array([0.1, 0.2, -0.1, 1.0, -1.0, 0.5]), np.array([0.4, 0.5, 0.2])
    np.testing.assert_array_equal(back.step(x, u), m.step(x, u))
    assert load_surrogate(tmp_path / "db.pt", kind=None).kind == "deadband"
    with pytest.raises(ValueError, match="deadband"):
        load_surrogate(tmp_path / "db.pt", kind="static")


def test_tiny_horizontal_run_writes_the_documented_keys(tmp_path):
    from agents.sysid.cli import main

    out, docs = tmp_path / "run", tmp_path / "docs"
    main(
        ["--out", str(out), "--params", '{"gravity": 0}', "--world", "horizontal", "--records", "4", "--heldout", "1",
         "--duration", "1.5", "--max-epochs", "10", "--adam-epochs", "10", "--adam-time", "1", "--dyn-iters", "2",
         "--window", "10", "--db-iters", "2", "--db-window", "20", "--replay-steps", "0", "--diagnostics", "0",
         "--no-progress", "--docs", str(docs)]
    )  # fmt: skip
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["world"] == "horizontal" and saved["arm_params"]["gravity"] == 0.0
    for name in ("static-h10-70/15/15", "static-h20-80/10/10", "static-h20-70/15/15"):
        for part in ("train", "validation", "test"):
            assert set(saved[name][part]) >= {"mse", "mse_std", "r", "r2"}
    for name in ("dynamic-narx-residual", "dynamic-deadband", "dynamic-chain"):
        for part in ("train", "validation", "test"):
            assert set(saved[name][part]) >= {"mse", "mse_std", "r", "r2"}
        assert set(saved[name]["static_on_test_records"]) == {"mse", "r"}
    db = saved["dynamic-deadband"]
    assert db["static_on_test_records"]["mse"] == db["test_static"]["mse"]
    assert db["test"]["n"] == db["test_static"]["n"]  # the same samples
    assert set(saved["data"]["edge_fraction"]) == {"minus", "plus"}
    hz = db["test_horizon"]  # from the measured state, the model knows which edge holds each link
    assert hz["windows"] > 0 and hz["model"]["mse"] < hz["static"]["mse"] / 5, hz
    load_surrogate(out / "models" / "deadband-horizontal.pt", kind="deadband", params=HORIZONTAL)
    chain = saved["dynamic-chain"]  # the rigid chain, identified by least squares on the free samples
    assert chain["identification"]["fitted"]["inertia"] == pytest.approx(0.0852, rel=0.2)
    assert chain["test"]["mse"] < chain["static_on_test_records"]["mse"] / 5, chain["test"]
    load_surrogate(out / "models" / "chain-horizontal.pt", kind="chain", params=HORIZONTAL)
    pred = saved["predictability"]  # the plant's own replays and the model's free run by horizon
    assert [lv["eps"] for lv in pred["levels"]] == [0.0, 1e-6, 1e-4, 1e-3]
    assert pred["levels"][0]["test"]["mse"] == 0.0  # no noise: the replay is the record
    assert pred["static_on_test_records"]["n"] == db["test"]["n"]
    assert [c["horizon"] for c in pred["horizon_curve"]] == [20, 50, 100, 200]  # 300-sample records
    assert [lv["eps"] for lv in pred["feedback_hold"]["levels"]] == [1e-6, 1e-4]
    assert "predictability.png" in saved["figures"] and (docs / "sysid" / "horizontal" / "predictability.png").is_file()
    assert (docs / "sysid" / "horizontal" / "metrics.json").is_file()
    page = (docs / "sysid.md").read_text()
    assert "`horizontal` world" in page and "static on the same samples" in page
    assert "How far ahead the plant can be predicted" in page and "`acceleration`" in page
    (docs / "sysid.md").unlink()
    main(["--render-only", "--docs", str(docs), "--no-progress"])
    assert (docs / "sysid.md").read_text() == page
