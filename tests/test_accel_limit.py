"""benchmarks.accel_limit: the crossing time it prints, and a rerun that keeps what is stored."""

from __future__ import annotations

import json

import numpy as np
import pytest


def _integrated_crossing(backlash: float, accel: float, vmax: float, dt: float = 1e-5) -> float:
    """Rest-to-rest time through ``backlash``, accelerating at the limit and braking as late as
    possible, integrated step by step (an independent check of the closed form)."""
    x = v = t = 0.0
    while True:
        braking = v * v / (2 * accel)  # distance to stop from v
        a = -accel if x + braking >= backlash else (accel if v < vmax else 0.0)
        v = min(max(v + a * dt, 0.0), vmax)
        x += v * dt
        t += dt
        if v == 0.0 and t > dt:
            return t


@pytest.mark.parametrize("accel", [20.0, 320.0, 5000.0])
def test_the_crossing_time_is_bang_bang_with_the_speed_cap(accel):
    from benchmarks.reports.accel_limit import crossing_time

    b, vmax = np.pi / 3, np.pi / 16 / 0.005
    assert crossing_time(b, accel, vmax) == pytest.approx(_integrated_crossing(b, accel, vmax), rel=2e-3)
    assert crossing_time(b, 1e9, vmax) == pytest.approx(b / vmax, rel=1e-5)


def test_a_rerun_keeps_the_stored_results_and_measures_the_rest_and_fresh_measures_all(tmp_path):
    from benchmarks import accel_limit

    page = tmp_path / "accel_limit.md"
    base = ["--tasks", "rhombus", "--suite", "smoke", "--max-steps", "5", "--out", str(page)]
    accel_limit.main(["--limits", "20", *base])
    data = json.loads(page.with_suffix(".json").read_text())
    assert [(r["agent"], r["accel_limit"]) for r in data["rows"]] == [
        ("ik-bc", None),
        ("hold", None),
        ("ik-bc-accel", 20.0),
    ]
    data["rows"][2]["mse"] = 123.0  # a stored result: a rerun of the same protocol keeps it
    page.with_suffix(".json").write_text(json.dumps(data))
    accel_limit.main(["--limits", "20", *base])
    again = json.loads(page.with_suffix(".json").read_text())
    assert again["rows"][2]["mse"] == 123.0 and "| 123 (" in page.read_text()
    accel_limit.main(["--limits", "20", *base, "--fresh"])
    assert json.loads(page.with_suffix(".json").read_text())["rows"][2]["mse"] != 123.0
    accel_limit.main(["--limits", "20", "320", *base])  # another protocol: measured again, every limit a column
    rows = json.loads(page.with_suffix(".json").read_text())["rows"]
    assert [r["accel_limit"] for r in rows if r["agent"] == "ik-bc-accel"] == [20.0, 320.0]
    assert "ik-bc-accel, accel_limit 20 (the track's)" in page.read_text()


def test_bad_arguments_are_refused(tmp_path, capsys):
    from benchmarks import accel_limit

    for argv in (["--limits", "0"], ["--limits", "nan"], ["--max-steps", "0"], ["--tasks", "square"],
                 ["--out", str(tmp_path / "x.json")], ["--render-only", "--out", str(tmp_path / "none.md")]):  # fmt: skip
        with pytest.raises(SystemExit) as e:
            accel_limit.main(argv)
        assert e.value.code == 2
    assert not list(tmp_path.iterdir())


def test_the_learners_section_sets_runs_at_another_limit_beside_the_tracks_and_nothing_else():
    from benchmarks.reports.accel_limit import render_learners

    def row(seed, mse, **env):
        return {"algo": "sac", "training_env_id": "CDRA-Track-Horizontal-v0", "training_steps": 400_000,
                "training_env_kwargs": {"action_mode": "acceleration", **env}, "training_hyperparams": {"gamma": 0.95},
                "env_id": "CDRA-Track-Horizontal-v0", "family": "shapes", "amplitude": None, "episodes": 32,
                "duration": 20.0, "mse": mse, "training_seed": seed, "time_on_stop_s": 2.0}  # fmt: skip

    track = [row(0, 0.02), row(1, 0.04)]
    other = [row(0, 0.005, accel_limit=1280.0)]
    unrelated = {**row(0, 0.3), "training_env_id": "CDRA-Track-v0"}  # never trained at another limit
    assert render_learners([*track, unrelated], 20.0) == []
    lines = [line for line in render_learners([*track, *other, unrelated], 20.0) if line.startswith("| sac")]
    assert len(lines) == 2
    assert "| 20 (the track's) | 2 | 0.03 | 0: 0.02, 1: 0.04 | 2.0 |" in lines[0]
    assert "| 1280 | 1 | 0.005 | 0: 0.005 | 2.0 |" in lines[1]
