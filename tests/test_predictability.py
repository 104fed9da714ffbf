"""The plant's own replays with noisy inputs (agents.sysid.predictability): the bound on any free run.

The paper's world, where gravity holds every link on one edge of its deadband, is determined by its
inputs; the horizontal world, where the links float inside their deadbands, is not."""

from __future__ import annotations

import numpy as np
import pytest

from agents.surrogates import MODELS_DIR, load_surrogate
from agents.sysid.data import ChirpConfig, generate
from agents.sysid.deadband import state_records
from agents.sysid.predictability import horizon_curve, plant_sensitivity
from cdra_gym.physics import ArmParams

SHORT = ChirpConfig(n_records=2, record_duration=2.0, ramp=0.5)


@pytest.fixture(scope="module")
def worlds() -> dict[str, tuple[ArmParams, list]]:
    out = {}
    for name, params in (("paper", ArmParams()), ("horizontal", ArmParams(gravity=0.0))):
        out[name] = (params, generate(SHORT, params, seed=3, progress=False))
    return out


def test_replay_without_noise_is_the_record_and_noise_moves_the_floating_arm(worlds):
    level = {}
    for name, (params, ds) in worlds.items():
        sens = plant_sensitivity(params, ds.records(), [1], noise=(0.0, 1e-3), seed=0)
        exact, noisy = sens["levels"]
        # the plant is deterministic: its replay from the same rest state with the same inputs is the record
        assert exact["test"]["mse"] == 0.0
        assert all(t == float("inf") for ts in exact["time_to_departure_s"].values() for t in ts)
        assert len(exact["mean_departure_m"]) == round(SHORT.record_duration / params.control_dt) // 10
        level[name] = noisy
    # 1 mrad of input noise: gravity keeps the arm within 10 cm of its record on every record, while
    # the floating arm departs by 10 cm within the 2 s records (measured 0.2 s median on 8 s records)
    assert level["paper"]["time_to_departure_s"]["0.1"] == [float("inf")] * 2
    assert level["paper"]["test"]["mse"] < 1e-4
    assert np.isfinite(level["horizontal"]["median_time_to_departure_s"]["0.1"])
    assert level["horizontal"]["test"]["mse"] > 100 * level["paper"]["test"]["mse"]


def test_sensitivity_rejects_bad_arguments(worlds):
    params, ds = worlds["paper"]
    with pytest.raises(ValueError, match="noise"):
        plant_sensitivity(params, ds.records(), [1], noise=(-1e-3,))
    with pytest.raises(ValueError, match="noise"):
        plant_sensitivity(params, ds.records(), [1], noise=(float("nan"),))
    with pytest.raises(ValueError, match="index"):
        plant_sensitivity(params, ds.records(), [2])
    with pytest.raises(ValueError, match="at least one"):
        plant_sensitivity(params, [], [])


def test_horizon_curve_keeps_the_horizons_that_fit(worlds):
    params, ds = worlds["horizontal"]
    model = load_surrogate(kind="deadband", params=params)
    static = load_surrogate(MODELS_DIR / "static-horizontal.pt", params=params)
    recs = state_records(ds)
    curve = horizon_curve(model, static, recs, horizons=(20, 100, 400, 10_000))
    assert [c["horizon"] for c in curve] == [20, 100]
    short, longer = curve
    assert short["windows"] > longer["windows"] > 0
    # from the measured state the model knows which edge holds each link: 20 steps ahead it is far
    # closer to the plant than the static map (the shipped model: 9.8e-6 against 9.5e-2 on 8 s records)
    assert short["model"]["mse"] < short["static"]["mse"] / 5
    assert short["model"]["mse"] <= longer["model"]["mse"]
