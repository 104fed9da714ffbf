"""System identification: LM, splits and scalings, surrogate files, the CLI on a tiny budget."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest
import torch

from agents.surrogates import (
    DynamicSurrogate,
    MapMinMax,
    StaticSurrogate,
    TanhNet,
    load_surrogate,
    save_surrogate,
)
from agents.sysid.data import ChirpConfig, Dataset, generate, soft_clip
from agents.sysid.lm import TanhMLP, tanh_mlp_jacobian, train
from agents.sysid.metrics import fit_metrics
from agents.sysid.static import divide_random
from cdra_gym.physics import ArmParams, holding_pulley_angles

torch.set_num_threads(1)


def random_net(n_in: int, hidden: int, n_out: int, rng: np.random.Generator) -> TanhNet:
    x_lo = rng.uniform(-1, 0, n_in)
    y_lo = rng.uniform(-1, 0, n_out)
    return TanhNet(
        rng.normal(size=(hidden, n_in)),
        rng.normal(size=hidden),
        rng.normal(size=(n_out, hidden)) * 0.3,
        rng.normal(size=n_out) * 0.1,
        MapMinMax(x_lo, x_lo + rng.uniform(0.5, 2, n_in)),
        MapMinMax(y_lo, y_lo + rng.uniform(0.5, 2, n_out)),
    )


def random_dynamic(rng: np.random.Generator, na: int = 2, nb: int = 3) -> DynamicSurrogate:
    static = random_net(3, 5, 2, rng)
    return DynamicSurrogate(static, random_net(2 * na + 3 + 3 * (nb - 1), 4, 2, rng), na, nb)


META = {"arm_params": ArmParams().to_dict(), "metrics": {"test": {"mse": 1.0}}}


# ------------------------------------------------------------------------------ LM
def test_analytic_jacobian_matches_autograd():
    net = TanhMLP(4, 6, 2, seed=3)
    x = torch.randn(5, 4, dtype=torch.float64)
    out, jac = tanh_mlp_jacobian(net, x)
    params = dict(net.named_parameters())

    def f(*flat):
        p = dict(zip(params, flat, strict=True))
        return torch.func.functional_call(net, p, (x,)).reshape(-1)

    auto = torch.autograd.functional.jacobian(f, tuple(params.values()))
    auto = torch.cat([a.reshape(a.shape[0], -1) for a in auto], dim=1)
    assert torch.allclose(out, net(x))
    assert torch.allclose(jac, auto, atol=1e-12)


def test_lm_decreases_loss_and_reaches_known_solution():
    # targets from a known net; LM started 0.3 away (per weight) must recover its weights exactly
    rng = np.random.default_rng(0)
    teacher = TanhMLP(2, 3, 1, seed=11)
    x = torch.as_tensor(rng.uniform(-1, 1, (400, 2)))
    xv = torch.as_tensor(rng.uniform(-1, 1, (100, 2)))
    with torch.no_grad():
        y, yv = teacher(x), teacher(xv)
    student = TanhMLP(2, 3, 1, seed=11)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in student.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=g, dtype=p.dtype))
    res = train(student, x, y, xv, yv, "lm", max_epochs=100, max_fail=100)
    assert res.train_curve[-1] < 1e-20 * res.train_curve[0]
    assert all(
        b <= a for a, b in zip(res.train_curve, res.train_curve[1:], strict=False)
    )  # LM never accepts a worse step
    w = torch.cat([p.detach().flatten() for p in student.parameters()])
    w_true = torch.cat([p.detach().flatten() for p in teacher.parameters()])
    assert torch.max(torch.abs(w - w_true)) < 1e-8


def test_lm_beats_adam_on_the_same_problem():
    rng = np.random.default_rng(1)
    teacher = TanhMLP(3, 5, 2, seed=2)
    x = torch.as_tensor(rng.uniform(-1, 1, (300, 3)))
    with torch.no_grad():
        y = teacher(x)
    lm, adam = TanhMLP(3, 5, 2, seed=9), TanhMLP(3, 5, 2, seed=9)
    train(lm, x, y, x, y, "lm", max_epochs=100, max_fail=20)
    train(adam, x, y, x, y, "adam", max_epochs=100, max_fail=20)
    with torch.no_grad():
        assert torch.mean((lm(x) - y) ** 2) < torch.mean((adam(x) - y) ** 2)


def test_training_rejects_bad_budget():
    net = TanhMLP(1, 2, 1)
    x = torch.zeros(4, 1, dtype=torch.float64)
    with pytest.raises(ValueError, match="max_epochs"):
        train(net, x, x, x, x, "lm", max_epochs=0)


# ------------------------------------------------------------------------------ splits and scalings
@pytest.mark.parametrize(
    ("n", "ratios", "sizes"), [(1000, (0.7, 0.15, 0.15), (700, 150, 150)), (999, (0.8, 0.1, 0.1), (799, 100, 100))]
)
def test_divide_random_sizes_and_disjoint(n, ratios, sizes):
    split = divide_random(n, ratios, np.random.default_rng(0))
    assert (len(split.train), len(split.validation), len(split.test)) == sizes
    allidx = np.concatenate([split.train, split.validation, split.test])
    assert np.array_equal(np.sort(allidx), np.arange(n))


def test_divide_random_rejects_bad_ratios():
    with pytest.raises(ValueError, match="sum"):
        divide_random(10, (0.7, 0.2, 0.2), np.random.default_rng(0))


def test_mapminmax_as_matlab():
    x = np.array([[0.0, 5.0, 2.0], [1.0, 7.0, 2.0], [0.5, 6.0, 2.0]])
    s = MapMinMax.fit(x)
    z = s.apply(x)
    assert np.allclose(z[:, :2].min(axis=0), -1) and np.allclose(z[:, :2].max(axis=0), 1)
    assert np.allclose(z[2, :2], 0.0)
    assert np.allclose(z[:, 2], -1.0)  # a constant row: shifted, gain 1, as mapminmax
    assert np.allclose(s.reverse(z), x)


def test_fit_metrics_against_hand_computation():
    t = np.array([[1.0, 0.0], [2.0, 1.0], [3.0, -1.0]])
    p = t + np.array([[0.1, 0.0], [0.0, -0.2], [0.0, 0.0]])
    m = fit_metrics(p, t)
    sq = np.array([0.01, 0.0, 0.0, 0.04, 0.0, 0.0])
    assert m["mse"] == pytest.approx(sq.mean()) and m["mse_std"] == pytest.approx(sq.std())
    assert m["r"] == pytest.approx(np.corrcoef(p.ravel(), t.ravel())[0, 1])
    assert m["r2"] == pytest.approx(m["r"] ** 2)


# ------------------------------------------------------------------------------ data
def test_chirp_data_deterministic_and_roundtrip(tmp_path):
    cfg = ChirpConfig(n_records=2, record_duration=0.3, ramp=0.1)
    a, b = generate(cfg, seed=4, progress=False), generate(cfg, seed=4, progress=False)
    assert np.array_equal(a.u, b.u) and np.array_equal(a.y, b.y)
    assert a.u.shape == (120, 3) and a.y.shape == (120, 2) and a.n_records == 2
    for key in ("arm_params", "excitation", "seed", "git_revision"):
        assert key in a.metadata
    path = a.save(tmp_path / "d.npz")
    c = Dataset.load(path)
    assert np.array_equal(c.u, a.u) and c.metadata == json.loads(json.dumps(a.metadata))
    assert set(c.extra) == set(a.extra)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="bad.npz"):
        Dataset.load(tmp_path / "bad.npz")


def test_chirp_config_validation():
    with pytest.raises(ValueError, match="mode"):
        ChirpConfig(mode="random")
    with pytest.raises(ValueError, match="amplitude"):
        ChirpConfig(amplitude_min=2.0, amplitude_max=1.0)


def test_soft_clip_is_continuous_and_bounded():
    x = np.linspace(-5, 5, 10001)
    y = soft_clip(x, 1.0)
    assert np.all(np.abs(y) < 1.0) and np.all(np.diff(y) > 0)
    assert np.array_equal(y[np.abs(x) <= 0.7], x[np.abs(x) <= 0.7])
    assert np.max(np.abs(np.diff(np.diff(y)))) < 1e-5  # no kink at the knee


# ------------------------------------------------------------------------------ surrogates
def test_static_jacobian_matches_finite_differences():
    model = StaticSurrogate(random_net(3, 7, 2, np.random.default_rng(2)))
    u = np.array([0.3, -0.2, 0.8])
    jac = model.jacobian(u)
    eps = 1e-6
    fd = np.stack([(model.predict(u + eps * e) - model.predict(u - eps * e)) / (2 * eps) for e in np.eye(3)], axis=1)
    assert jac.shape == (2, 3) and np.allclose(jac, fd, atol=1e-7)
    assert model.predict(np.stack([u, u])).shape == (2, 2)
    with pytest.raises(ValueError, match="shape"):
        model.predict(np.zeros(4))


def test_dynamic_step_simulate_and_jacobians():
    rng = np.random.default_rng(3)
    model = random_dynamic(rng)
    y_hist, u_hist = rng.normal(size=(2, 2)) * 0.1, rng.normal(size=(3, 3)) * 0.5
    jy, ju = model.jacobians(y_hist, u_hist)
    assert jy.shape == (2, 4) and ju.shape == (2, 9)
    eps = 1e-6
    for hist, jac, which in ((y_hist, jy, "y"), (u_hist, ju, "u")):
        flat = hist.ravel()
        for i in range(flat.size):
            d = np.zeros_like(flat)
            d[i] = eps
            plus = (flat + d).reshape(hist.shape)
            minus = (flat - d).reshape(hist.shape)
            if which == "y":
                fd = (model.step(plus, u_hist) - model.step(minus, u_hist)) / (2 * eps)
            else:
                fd = (model.step(y_hist, plus) - model.step(y_hist, minus)) / (2 * eps)
            assert np.allclose(jac[:, i], fd, atol=1e-6), (which, i)
    # simulate is repeated step
    u_seq = rng.normal(size=(6, 3)) * 0.5
    u0 = rng.normal(size=(2, 3)) * 0.5
    sim = model.simulate(y_hist, u_seq, u0_hist=u0)
    ys, us = list(y_hist), list(u0)
    for k in range(6):
        us.append(u_seq[k])
        ys.append(model.step(np.array(ys[-2:]), np.array(us[-3:])))
        assert np.allclose(sim[k], ys[-1], atol=1e-12)
    with pytest.raises(ValueError, match="y_hist"):
        model.step(np.zeros((3, 2)), u_hist)


@pytest.mark.parametrize("kind", ["static", "dynamic"])
def test_save_load_roundtrip_exact(tmp_path, kind):
    rng = np.random.default_rng(4)
    model = StaticSurrogate(random_net(3, 6, 2, rng)) if kind == "static" else random_dynamic(rng)
    save_surrogate(model, tmp_path / "m.pt", META)
    loaded = load_surrogate(tmp_path / "m.pt", kind=kind)
    assert type(loaded) is type(model)
    a, b = model.state_dict(), loaded.state_dict()
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    meta = json.loads((tmp_path / "m.json").read_text())
    assert meta["kind"] == kind and meta["arm_params"] == META["arm_params"] and "u" in meta["signals"]
    u = rng.normal(size=(4, 3))
    if kind == "static":
        assert np.array_equal(model.predict(u), loaded.predict(u))
    else:
        y0 = rng.normal(size=(2, 2))
        assert np.array_equal(model.simulate(y0, u), loaded.simulate(y0, u))


def _saved(tmp_path):
    model = StaticSurrogate(random_net(3, 4, 2, np.random.default_rng(5)))
    save_surrogate(model, tmp_path / "s.pt", META)
    return tmp_path / "s.pt", tmp_path / "s.json"


def test_load_refuses_missing_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope"):
        load_surrogate(tmp_path / "nope.pt")
    pt, js = _saved(tmp_path)
    pt.unlink()
    with pytest.raises(FileNotFoundError, match=r"s\.pt"):
        load_surrogate(js)


def test_load_refuses_corrupt_and_mismatched_files(tmp_path):
    pt, js = _saved(tmp_path)
    meta = json.loads(js.read_text())
    with pytest.raises(ValueError, match=r"s\.json.*'dynamic'"):
        load_surrogate(pt, kind="dynamic")
    # weights changed behind the metadata's back
    pt.write_bytes(pt.read_bytes()[:-8] + b"garbage!")
    with pytest.raises(ValueError, match=r"s\.pt.*SHA-256"):
        load_surrogate(pt)
    # corrupt archive with a matching hash
    pt.write_bytes(b"definitely not a torch file")
    import hashlib

    js.write_text(json.dumps({**meta, "state_dict_sha256": hashlib.sha256(pt.read_bytes()).hexdigest()}))
    with pytest.raises(ValueError, match=r"s\.pt.*cannot be read"):
        load_surrogate(pt)
    # architecture that does not fit the tensors
    pt2, js2 = _saved(tmp_path / "b")
    meta2 = json.loads(js2.read_text())
    meta2["architecture"]["hidden"] = 9
    js2.write_text(json.dumps(meta2))
    with pytest.raises(ValueError, match=r"s\.pt.*shape"):
        load_surrogate(pt2)
    js2.write_text("{not json")
    with pytest.raises(ValueError, match=r"s\.json.*JSON"):
        load_surrogate(pt2)
    js2.write_text(json.dumps({**meta2, "format": "something else"}))
    with pytest.raises(ValueError, match="format"):
        load_surrogate(pt2)


def test_load_warns_on_other_params(tmp_path):
    pt, _ = _saved(tmp_path)
    with pytest.warns(UserWarning, match="payload_mass.*backlash|backlash.*payload_mass"):
        load_surrogate(pt, params=ArmParams(payload_mass=0.05, backlash=0.5))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_surrogate(pt, params=ArmParams())


def test_save_requires_arm_params(tmp_path):
    model = StaticSurrogate(random_net(3, 4, 2, np.random.default_rng(6)))
    with pytest.raises(ValueError, match="arm_params"):
        save_surrogate(model, tmp_path / "x.pt", {})


def test_shipped_defaults_load_and_fit_the_home_pose():
    params = ArmParams()
    static = load_surrogate(kind="static", params=params)
    dynamic = load_surrogate(kind="dynamic", params=params)
    u = holding_pulley_angles(np.zeros(3), params)
    assert np.linalg.norm(static.predict(u) - np.array(params.home_ee)) < 0.01
    y = dynamic.simulate(np.tile(params.home_ee, (dynamic.na, 1)), np.tile(u, (20, 1)))
    assert np.all(np.linalg.norm(y - np.array(params.home_ee), axis=1) < 0.01)
    assert static.metadata["metrics"]["test"]["mse"] <= 3.0e-4


# ------------------------------------------------------------------------------ CLI
def test_cli_tiny_budget(tmp_path, capsys):
    from agents.sysid.cli import main

    out = tmp_path / "run"
    metrics = main(
        ["--out", str(out), "--records", "4", "--heldout", "1", "--duration", "1.5", "--max-epochs", "15",
         "--adam-epochs", "20", "--adam-time", "2", "--dyn-iters", "3", "--window", "10", "--replay-steps", "15",
         "--diagnostics", "0", "--db-iters", "2", "--db-window", "20", "--no-progress", "--docs", str(tmp_path / "docs")]
    )  # fmt: skip
    saved = json.loads((out / "metrics.json").read_text())
    names = ["static-h10-70/15/15", "static-h20-80/10/10", "static-h20-70/15/15", "dynamic-narx-residual"]
    for name in names:
        for part in ("train", "validation", "test"):
            assert set(saved[name][part]) >= {"mse", "mse_std", "r", "r2"}
    assert "test_one_step" in saved["dynamic-narx-residual"]
    assert saved["static-h10-70/15/15"]["sizes"]["validation"] == round(0.15 * 3 * 300)
    assert set(saved["replay"]) == {"rhombus", "circle"}
    # the paper's 20-neuron net with the lower validation MSE is the one compared with Adam
    best = min((n for n in names if n.startswith("static-h20")), key=lambda n: saved[n]["validation"]["mse"])
    assert metrics["best_static"] == saved["best_static"] == best
    for name in names[:3]:  # 15 LM epochs on 4 chirps fit the static map (measured 8e-8 to 3e-7 m^2)
        assert np.isfinite(saved[name]["test"]["mse"]) and saved[name]["test"]["mse"] < 1e-5, name
    duel = saved["lm_vs_adam"]
    assert duel["lm"]["test"] == saved[best]["test"]
    lm, adam = duel["lm"]["test"]["mse"], duel["adam"]["test"]["mse"]
    assert duel["test_mse_ratio"] == pytest.approx(max(lm, adam) / min(lm, adam))
    # LM's 15 epochs beat Adam's 20 by orders of magnitude (measured 3e5x): the winner is LM
    assert duel["winner"] == "LM" and lm * 100 < adam
    for f in ("report.md", "dataset.npz", "figures/regression.png", "models/static.pt", "models/dynamic.json"):
        assert (out / f).is_file(), f
    assert "Table 2" in (tmp_path / "docs" / "sysid.md").read_text()
    assert (tmp_path / "docs" / "sysid" / "error_histogram.png").is_file()
    load_surrogate(out / "models" / "static.pt", params=ArmParams())
    load_surrogate(out / "models" / "dynamic.pt", kind="dynamic")
    ds = Dataset.load(out / "dataset.npz")
    assert ds.metadata["seed"] == 0 and ds.metadata["arm_params"] == ArmParams().to_dict()


def test_cli_help_documents_every_option(capsys):
    from agents.sysid.cli import parse_args

    with pytest.raises(SystemExit):
        parse_args(["--help"])
    text = capsys.readouterr().out
    for opt in (
        "--out",
        "--records",
        "--duration",
        "--max-epochs",
        "--dyn-iters",
        "--replay-steps",
        "--models-dir",
        "--docs",
        "--hold",
        "--flip-time",
        "--no-chain",
        "--no-predictability",
    ):
        assert opt in text


def test_data_flags_are_the_chirp_config_fields(capsys):
    from agents.sysid.cli import DATA_FLAGS, chirp_config, parse_args
    from agents.sysid.flags import field_docs

    names = [f.name for f in dataclasses.fields(ChirpConfig)]
    off = [f.name for f in dataclasses.fields(ChirpConfig) if f.metadata.get("flag", f.name) is None]
    assert sorted([n for flag in DATA_FLAGS for n in flag.fields] + off) == sorted(names)  # each field once
    assert [flag.option for flag in DATA_FLAGS] == [
        "--mode", "--records", "--duration", "--amplitude", "--f-start", "--f-end", "--hold", "--flip-time"
    ]  # fmt: skip
    assert chirp_config(parse_args(["--out", "x"])) == ChirpConfig()
    flags = ["--records", "5", "--amplitude", "0.5", "0.9", "--f-end", "0.3", "0.35", "--hold", "load"]
    assert chirp_config(parse_args(["--out", "x", *flags, "--flip-time", "0.5", "--mode", "pulley"])) == ChirpConfig(
        n_records=5, amplitude_min=0.5, amplitude_max=0.9, f_end_min=0.3, f_end_max=0.35, hold="load",
        flip_time=0.5, mode="pulley",
    )  # fmt: skip
    docs = field_docs(ChirpConfig)
    assert (
        set(docs) == set(names)
        and docs["n_records"] == "Number of independent records, each from rest in the home pose."
    )
    with pytest.raises(SystemExit):
        parse_args(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert docs["n_records"] in text and "MAX: Largest chirp amplitude" in text


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (["--seed", "-1"], "--seed"),
        (["--params", '{"substeps": 1001}'], "--params"),  # accepted, then refused by the plant in the first stage
        (["--records", "0"], "--records"),
        (["--duration", "0"], "--duration"),
        (["--duration", "nan"], "--duration"),
        (["--duration", "0.2"], "--duration"),  # 40 steps: shorter than the 60-step training window
        (["--amplitude", "0.9", "0.6"], "--amplitude"),
        (["--amplitude", "0", "0.6"], "--amplitude"),
        (["--f-start", "0.1", "0.02"], "--f-start"),
        (["--f-end", "0.4", "inf"], "--f-end"),
        (["--flip-time", "-1"], "--flip-time"),
        (["--flip-time", "0"], "--flip-time"),
        (["--max-epochs", "0"], "--max-epochs"),  # was read as "no limit given": 1000 epochs
        (["--adam-epochs", "0"], "--adam-epochs"),
        (["--adam-time", "0"], "--adam-time"),
        (["--na", "0"], "--na"),
        (["--nb", "2"], "--nb"),  # na = 2 needs nb >= 3
        (["--dyn-hidden", "0"], "--dyn-hidden"),
        (["--dyn-iters", "0"], "--dyn-iters"),
        (["--window", "0"], "--window"),
        (["--window", "2000"], "--window"),  # longer than the 8 s (1600-step) records
        (["--db-hidden", "0"], "--db-hidden"),
        (["--db-iters", "-1"], "--db-iters"),
        (["--db-window", "0"], "--db-window"),
        (["--db-window", "1600"], "--db-window"),
        (["--replay-steps", "-1"], "--replay-steps"),
        (["--diagnostics", "-1"], "--diagnostics"),
        (["--threads", "0"], "--threads"),
    ],
)
def test_cli_refuses_a_bad_flag_before_any_work(tmp_path, capsys, monkeypatch, flags, named):
    from agents.sysid import cli

    def no_work(*args, **kwargs):
        raise AssertionError("the run started before its flags were checked")

    monkeypatch.setattr(cli.sysid_data, "generate", no_work)
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        cli.main(["--out", str(out), "--no-progress", *flags])
    assert exc.value.code == 2
    assert named in capsys.readouterr().err
    assert not out.exists()


def test_cli_refuses_an_output_path_that_is_a_file_and_an_empty_render(tmp_path, capsys):
    from agents.sysid.cli import main

    (tmp_path / "file").write_text("")
    for flags, named in (
        (["--out", str(tmp_path / "file")], "--out"),
        (["--out", str(tmp_path / "run"), "--docs", str(tmp_path / "file")], "--docs"),
        (["--out", str(tmp_path / "run"), "--models-dir", str(tmp_path / "file")], "--models-dir"),
        (["--render-only", "--docs", str(tmp_path / "empty")], "--docs"),
    ):
        with pytest.raises(SystemExit) as exc:
            main([*flags, "--no-progress"])
        assert exc.value.code == 2, flags
        assert named in capsys.readouterr().err, flags
    assert not (tmp_path / "run").exists()
