"""Outside agents on the leaderboard and the submission of their rows: docs/submit.md's worked
example, run as the page writes it."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import benchmarks.leaderboard as lb
import benchmarks.leaderboard_plan as lb_plan
import benchmarks.leaderboard_publish as lb_publish
import benchmarks.leaderboard_record as lb_record
import benchmarks.leaderboard_runner as lb_runner
import benchmarks.reports.leaderboard as lb_page
from benchmarks.submit import check_submission
from benchmarks.submit import main as submit_main

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "submit.md"
PUBLISHED = json.loads((REPO / "docs" / "leaderboard" / "leaderboard.json").read_text())


def _blocks(kind: str) -> list[tuple[str, str]]:
    """(fence info, body) of the page's code blocks of a kind (python, bash)."""
    return [
        (info, body) for k, info, body in re.findall(r"```(\w+)([^\n]*)\n(.*?)```", PAGE.read_text(), re.S) if k == kind
    ]


def _run(command: str, cwd: Path) -> subprocess.CompletedProcess:
    """A command of the page, run in ``cwd`` by this test's Python, the checkout on the path."""
    argv = shlex.split(command)
    env_vars = {}
    while "=" in argv[0]:
        key, _, value = argv.pop(0).partition("=")
        env_vars[key] = value
    assert argv[0] == "python"
    path = ":".join(p for p in (env_vars.pop("PYTHONPATH", ""), str(REPO)) if p)
    env = {**__import__("os").environ, **env_vars, "PYTHONPATH": path, "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, *argv[1:]], cwd=cwd, env=env, capture_output=True, text=True, timeout=900)


def test_the_worked_example_of_docs_submit_runs_as_written(tmp_path):
    """The module of the page, its leaderboard command (an agent from a module on PYTHONPATH gets its
    row, equal to hold's, which is the published hold row), its submission, and its merge: refused by
    the published quick board, merged into a smoke board."""
    (info, code), *_ = [b for b in _blocks("python") if "file=" in b[0]]
    (tmp_path / info.split("file=")[1].strip()).write_text(code)
    board_cmd, row_cmd, merge_cmd = [b.strip() for _, b in _blocks("bash")]
    done = _run(board_cmd, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = {r["agent"]: r for r in json.loads((tmp_path / "runs/mine/leaderboard.json").read_text())["rows"]}
    hold = next(r for r in PUBLISHED["rows"] if r["agent"] == "hold" and r["task"] == "rhombus")
    assert rows["myagent:make"]["mse"] == rows["hold"]["mse"] == hold["mse"]
    assert "myagent:make" in (tmp_path / "runs/mine/leaderboard.html").read_text()
    assert "myagent:make" in (tmp_path / "runs/mine/leaderboard.md").read_text()

    done = _run(row_cmd, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    sub = json.loads((tmp_path / "myagent.json").read_text())
    assert sub["agent"] == "myagent:make" and [r["task"] for r in sub["rows"]] == ["rhombus"]
    assert set(sub["episodes"]) == {"rhombus"}

    # the published quick board refuses a smoke submission, saying why, and writes nothing
    published = tmp_path / "docs"
    (published / "leaderboard").mkdir(parents=True)
    (published / "leaderboard" / "leaderboard.json").write_text(json.dumps(PUBLISHED))
    done = _run(merge_cmd, tmp_path)
    assert done.returncode == 2 and "budget 'smoke' differs from the board's 'quick'" in done.stderr
    assert sorted(p.name for p in published.rglob("*")) == ["leaderboard", "leaderboard.json"]

    # a smoke board of hold alone takes it: rows, cells, figures and pages
    lb_runner.run(lb_plan.BUDGETS["smoke"], tmp_path / "runs/board", agents=["hold"], tasks=["rhombus"], quiet=True)
    smoke = tmp_path / "smoke-docs"
    lb_publish.publish(tmp_path / "runs/board", smoke)
    done = _run(merge_cmd.replace("--docs docs", f"--docs {smoke}"), tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    board = json.loads((smoke / "leaderboard/leaderboard.json").read_text())
    assert {r["agent"] for r in board["rows"]} == {"hold", "myagent:make"}
    assert {c["agent"] for c in board["cells"]} == {"hold", "myagent:make"}
    assert (smoke / "leaderboard/myagent-make_rhombus.png").is_file()
    assert (
        "myagent-make_rhombus.png" in json.loads((smoke / "leaderboard" / lb_page.FIGURE_MANIFEST).read_text())["files"]
    )
    for page in ("leaderboard.md", "leaderboard.html"):
        assert "myagent:make" in (smoke / page).read_text(), page
    # the page says when the merged rows were scored, at which revision, by which command
    merged = board["meta"]["merged"][0]
    line = next(
        x for x in (smoke / "leaderboard.md").read_text().splitlines() if x.startswith("- Rows of `myagent:make`")
    )
    assert merged["git_revision"] in line and merged["command"] in line
    # merged twice: refused unless --replace
    again = _run(merge_cmd.replace("--docs docs", f"--docs {smoke}"), tmp_path)
    assert again.returncode == 2 and "on the board already" in again.stderr
    assert _run(merge_cmd.replace("--docs docs", f"--docs {smoke} --replace"), tmp_path).returncode == 0


def test_an_sb3_model_file_is_an_agent_of_the_board(tmp_path):
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", gym.make("CDRA-Rhombus-v0"), learning_starts=10, seed=0, device="cpu")
    path = tmp_path / "models" / "mine.zip"
    path.parent.mkdir()
    model.save(path)
    assert (
        lb.main(["--budget", "tiny", "--agents", str(path), "--tasks", "rhombus", "--out", str(tmp_path / "run")]) == 0
    )
    (row,) = json.loads((tmp_path / "run" / "leaderboard.json").read_text())["rows"]
    assert row["agent"] == str(path) and row["steps"] == lb_plan.BUDGETS["tiny"].max_steps


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("no_such_module_here:make", "cannot import 'no_such_module_here'"),
        ("json:no_factory", "json has no callable 'no_factory'"),
        ("missing/model.zip", "no such model file"),
    ],
)
def test_an_unreachable_outside_agent_is_refused_before_any_job(tmp_path, capsys, spec, message):
    with pytest.raises(SystemExit) as exit_:
        lb.main(["--budget", "tiny", "--agents", spec, "--tasks", "rhombus", "--out", str(tmp_path / "run")])
    assert exit_.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_a_submission_with_bad_figures_is_refused_naming_each_fault():
    row = {k: 0.0 for k in lb_record.ROW_KEYS} | {"agent": "x", "task": "rhombus", "seed": 0, "mse": -1.0}
    sub = {
        "format": "cdra-gym-leaderboard-submission/1",
        "agent": "x",
        "rows": [row, {**row, "mse": 1e-3}, {**row, "task": "square", "seed": 1, "mse": float("nan")}],
        "run": {"budget": "smoke", "heldout_seeds": [1001], "heldout_duration": 5.0, "max_steps": None},
    }
    faults = check_submission(sub, PUBLISHED)
    assert "budget 'smoke' differs from the board's 'quick'" in faults
    assert "row 0: mse must be a finite number >= 0, got -1.0" in faults
    assert "row 2: mse must be a finite number >= 0, got nan" in faults
    assert "row 2: task 'square' is not one of the board's" in faults
    assert "two rows share a task and seed" in faults
    assert check_submission([], PUBLISHED) == ["not a submission (format must be 'cdra-gym-leaderboard-submission/1')"]


def test_submit_refuses_a_run_without_the_agent(tmp_path, capsys):
    (tmp_path / "leaderboard.json").write_text(json.dumps({"rows": [{"agent": "hold"}], "meta": {}}))
    with pytest.raises(SystemExit) as exit_:
        submit_main(["row", "--run", str(tmp_path), "--agent", "mine:make", "--out", str(tmp_path / "s.json")])
    assert exit_.value.code == 2 and "has no row of agent 'mine:make'; its agents: hold" in capsys.readouterr().err
    assert not (tmp_path / "s.json").exists()
