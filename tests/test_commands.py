"""Every documented command runs: each command of the README's results table and each page's measuring
command in ``benchmarks.pages``, on a tiny budget into a temporary directory, exits 0, writes nothing
in the checkout, and leaves every page it wrote equal to its data rendered.

The default tier checks that every documented command has its tiny run here and that each command's
module imports and explains its flags (``--help``): an import that fails, as physics_checks' once did,
shows in seconds. The tiny runs themselves are real processes of tens of seconds: the slow tier.
"""

from __future__ import annotations

import json
import os
import re
import runpy
import shlex
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from benchmarks.pages import PAGES

REPO = Path(__file__).resolve().parents[1]

SYSID_TINY = ["--records", "4", "--heldout", "1", "--duration", "1.5", "--max-epochs", "10", "--adam-epochs", "10",
              "--adam-time", "1", "--dyn-iters", "2", "--window", "10", "--db-iters", "2", "--db-window", "20",
              "--replay-steps", "15", "--diagnostics", "0", "--no-progress"]  # fmt: skip
"""A sysid run of seconds (4 chirp records of 1.5 s, a few epochs of each fit)."""


def _tiny_sweep(shipped: str, variant: str, tmp: Path) -> str:
    """The shipped sweep file cut to one variant trained for 64 steps (its base file, as shipped)."""
    data = yaml.safe_load((REPO / shipped).read_text())
    data["defaults"]["base"] = str((REPO / shipped).parent / data["defaults"]["base"])
    data["defaults"]["timesteps"] = 64
    data["variants"] = {variant: {**data["variants"][variant], "timesteps": 64}}
    path = tmp / Path(shipped).name
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _tiny_hyperparams(tmp: Path, algo: str = "sac") -> str:
    """agents/rl/hyperparams/ALGO.yml with 2 envs and 0.25 s training references (as the conftest fixture)."""
    from tests.conftest import tiny_recipe_file

    return str(tiny_recipe_file(tmp, algo))


@dataclass(frozen=True)
class Recipe:
    """The tiny run of some documented commands."""

    documented: tuple[str, ...]
    """The commands as the README or ``benchmarks.pages`` write them."""
    runs: Callable[[Path], list[list[str]]]
    """The ``python -m`` argument lists to run in order, given the temporary directory (may write
    inputs into it)."""
    pages: tuple[str, ...] = ()
    """Pages of ``benchmarks.pages`` the runs write into TMP/docs, each to equal its data there rendered."""
    check: Callable[[Path], None] | None = None
    """Further checks of what the runs wrote into TMP."""


def _env_speed_wrote_every_entry(tmp: Path) -> None:
    from benchmarks import env_speed

    data = json.loads((tmp / "docs" / "benchmarks.json").read_text())
    assert set(data["batch"]) == {str(n) for n in env_speed.BATCH_SIZES}
    assert data["compile_s"]["first run (empty cache)"] > 0
    assert "## Targets" in (tmp / "docs" / "benchmarks.md").read_text()


def _validation_has_one_row_per_amplitude(tmp: Path) -> None:
    # the second run found its row and measured nothing again
    rows = [json.loads(line) for line in (tmp / "validation.jsonl").read_text().splitlines()]
    assert [(r["family"], r["amplitude"]) for r in rows] == [("random", 1.0), ("random", 1.2), ("shapes", None)]
    assert all(len(r["per_episode_mse"]) == 2 and r["mse"] > 0 for r in rows)
    assert all(r["training_seed"] == 0 and r["training_env_id"] == "CDRA-Track-v0" for r in rows)
    from benchmarks.reports.rl_tuning import render_validation

    section = render_validation(tmp / "validation.jsonl").splitlines()
    cells = [line for line in section if line.startswith("| sac on CDRA-Track-v0")]
    assert [c.split(" | ")[1] for c in cells] == ["1", "1.2", "shapes"] and all(" | 1 | " in c for c in cells)


def _mpc_report_says_how_long_it_ran(tmp: Path) -> None:
    page = (tmp / "docs" / "mpc.md").read_text()
    assert "3 steps for the paper tasks" in page and "CDRA-Track-v0, 0.015 s each" in page
    assert all((tmp / "docs" / "mpc" / run / "trajectory.png").is_file() for run in ("rhombus_physics_default",
               "circle_horizontal_nn-mpc"))  # fmt: skip


RECIPES: dict[str, Recipe] = {
    "sysid": Recipe(
        ("python -m agents.sysid --out runs/sysid", "python -m agents.sysid --out DIR --docs docs",
         "python -m agents.sysid --params '{\"gravity\": 0}' --world horizontal --out DIR --docs docs"),
        lambda t: [
            ["agents.sysid", "--out", f"{t}/sysid", "--models-dir", f"{t}/models", "--docs", f"{t}/docs", *SYSID_TINY],
            ["agents.sysid", "--params", '{"gravity": 0}', "--world", "horizontal", "--out", f"{t}/horizontal",
             "--docs", f"{t}/docs", *SYSID_TINY],
        ],
        ("sysid.md",),
    ),
    "nn_mpc": Recipe(
        ("python -m agents.nn_mpc --task rhombus --out runs/mpc",),
        lambda t: [["agents.nn_mpc", "--task", "rhombus", "--steps", "20", "--out", f"{t}/mpc"]],
    ),
    "mpc": Recipe(
        ("python -m benchmarks.mpc_report", "python -m benchmarks.mpc_speed"),
        lambda t: [
            ["benchmarks.mpc_speed", "--steps", "2", "--tasks", "rhombus", "--doc", f"{t}/docs/mpc.md"],
            ["benchmarks.mpc_report", "--steps", "3", "--tracks", "1", "--doc", f"{t}/docs/mpc.md"],
            ["benchmarks.mpc_report", "--steps", "3", "--only-horizontal", "--doc", f"{t}/docs/mpc.md"],
        ],
        ("mpc.md",),
        _mpc_report_says_how_long_it_ran,
    ),
    "mpc_adaptive": Recipe(
        ("python -m benchmarks.mpc_adaptive",),
        lambda t: [["benchmarks.mpc_adaptive", "--budget", "tiny", "--out", f"{t}/docs/mpc/adaptive", "--page",
                    f"{t}/docs/mpc_adaptive.md"]],
        ("mpc_adaptive.md",),
    ),
    "rl_train": Recipe(
        ("python -m agents.rl.train --algo sac --env CDRA-Track-v0 --out runs/sac",),
        lambda t: [["agents.rl.train", "--algo", "sac", "--env", "CDRA-Track-v0", "--timesteps", "64",
                    "--hyperparams", _tiny_hyperparams(t), "--out", f"{t}/sac", "--no-progress"]],
    ),
    "rl_train_residual": Recipe(
        ("python -m agents.rl.train --algo residual-sac --env CDRA-Track-v0 --out runs/residual-sac",),
        lambda t: [["agents.rl.train", "--algo", "residual-sac", "--env", "CDRA-Track-v0", "--timesteps", "64",
                    "--hyperparams", _tiny_hyperparams(t, "residual-sac"), "--out", f"{t}/residual-sac",
                    "--no-progress"]],
    ),
    "rl_validate": Recipe(
        ("python -m agents.rl.train --algo sac --env CDRA-Track-v0 --out runs/sac",  # the run it validates
         "python -m agents.rl.validate --algo sac RUN --amplitude 1.0 1.2 --out runs/validation.jsonl"),
        lambda t: [["agents.rl.train", "--algo", "sac", "--env", "CDRA-Track-v0", "--timesteps", "64",
                    "--hyperparams", _tiny_hyperparams(t), "--out", f"{t}/sac", "--no-progress"],
                   ["agents.rl.validate", "--algo", "sac", f"{t}/sac", "--amplitude", "1.0", "1.2", "--episodes", "2",
                    "--duration", "0.25", "--out", f"{t}/validation.jsonl"],
                   ["agents.rl.validate", "--algo", "sac", f"{t}/sac", "--amplitude", "1.2", "--episodes", "2",
                    "--duration", "0.25", "--out", f"{t}/validation.jsonl"],
                   ["agents.rl.validate", "--algo", "sac", f"{t}/sac", "--family", "shapes", "--episodes", "2",
                    "--duration", "0.25", "--out", f"{t}/validation.jsonl"]],
        check=lambda t: _validation_has_one_row_per_amplitude(t),
    ),
    "rl_zoo": Recipe(
        ("python -m rl_zoo3.train --algo sac --env CDRA-Track-v0 --gym-packages cdra_gym "
         "-conf agents/rl/hyperparams/sac.yml",),
        lambda t: [["rl_zoo3.train", "--algo", "sac", "--env", "CDRA-Track-v0", "--gym-packages", "cdra_gym",
                    "-conf", _tiny_hyperparams(t), "-n", "64", "-params", "learning_starts:32", "--eval-freq", "-1",
                    "--log-folder", f"{t}/zoo"]],
    ),
    "rl_tune": Recipe(
        ("python -m agents.rl.tune --algo sac --env CDRA-Track-v0 --trials 12 --timesteps 20000 --out runs/tune",),
        lambda t: [["agents.rl.tune", "--algo", "sac", "--trials", "1", "--timesteps", "64", "--out", f"{t}/tune",
                    "--conf", _tiny_hyperparams(t), "--docs", f"{t}/docs/rl_track_tuning.md"]],
        ("rl_track_tuning.md",),
    ),
    "rl_sweep": Recipe(
        ("python -m agents.rl.sweep --out runs/sweep --docs docs/rl_tuning.md",),
        lambda t: [["agents.rl.sweep", "--variants", _tiny_sweep("agents/rl/sweep.yaml", "base", t),
                    "--out", f"{t}/sweep", "--docs", f"{t}/docs/rl_tuning.md"]],
        ("rl_tuning.md",),
    ),
    "rl_sweep_accel": Recipe(
        ("python -m agents.rl.sweep --variants agents/rl/sweep_accel.yaml --out runs/sweep "
         "--docs docs/rl_tuning_accel.md",),
        lambda t: [["agents.rl.sweep", "--variants", _tiny_sweep("agents/rl/sweep_accel.yaml", "accel-sac", t),
                    "--out", f"{t}/sweep", "--docs", f"{t}/docs/rl_tuning_accel.md"]],
        ("rl_tuning_accel.md",),
    ),
    "leaderboard": Recipe(
        ("python -m benchmarks.leaderboard --budget quick --out runs/quick",),
        lambda t: [["benchmarks.leaderboard", "--budget", "smoke", "--agents", "hold", "--tasks", "rhombus",
                    "--workers", "1", "--out", f"{t}/board"]],
    ),
    "leaderboard_publish": Recipe(
        ("python -m benchmarks.leaderboard --budget quick --out DIR --publish",),
        lambda t: [["benchmarks.leaderboard", "--budget", "smoke", "--agents", "hold", "--tasks", "rhombus",
                    "--workers", "1", "--out", f"{t}/board", "--publish", "--docs", f"{t}/docs"]],
        ("leaderboard.md", "leaderboard.html"),
    ),
    "reproduction": Recipe(
        ("python -m benchmarks.reproduction",),
        lambda t: [["benchmarks.reproduction", "--docs", f"{t}/docs"]],
        ("reproduction.md",),
    ),
    "env_speed": Recipe(
        ("python -m benchmarks.env_speed",),
        lambda t: [["benchmarks.env_speed", "--steps", "10", "--repeats", "1", "--baseline", "", "--batch-steps",
                    "40", "--out", f"{t}/docs/benchmarks.md"]],
        ("benchmarks.md",),
        _env_speed_wrote_every_entry,
    ),
    "physics_checks": Recipe(
        ("python -m benchmarks.physics_checks",),
        lambda t: [["benchmarks.physics_checks", "--steps", "20", "--substeps", "1", "--out",
                    f"{t}/docs/physics_measurements.md"]],
        ("physics_measurements.md",),
    ),
    "presets": Recipe(
        ("python -m benchmarks.presets",),
        lambda t: [["benchmarks.presets", "--steps", "20", "--out", f"{t}/docs"]],
        ("presets.md",),
    ),
    "accel_limit": Recipe(
        ("python -m benchmarks.accel_limit",),
        lambda t: [["benchmarks.accel_limit", "--limits", "20", "320", "--tasks", "rhombus", "heldout-horizontal",
                    "--suite", "smoke", "--max-steps", "20", "--out", f"{t}/docs/accel_limit.md"]],
        ("accel_limit.md",),
    ),
}  # fmt: skip

NOT_RUN: dict[str, str] = {}
"""Documented commands with no way yet to run into a temporary directory, and why."""


def documented_commands() -> set[str]:
    """The commands in the first column of the README's results table and every page's measuring
    command (``Page.command``, several joined by "; ")."""
    readme = (REPO / "README.md").read_text()
    table = readme.split("## Reproduce the results", 1)[1].split("\n\n", 2)[2].split("\n\n", 1)[0]
    found = set()
    for row in table.splitlines()[2:]:
        found.update(re.findall(r"`(python -m [^`]+)`", row.split(" | ")[0]))
    for page in PAGES:
        found.update(c.strip() for c in page.command.split(";"))
    return found


def _module(command: str) -> str:
    return shlex.split(command)[2]


def test_every_documented_command_has_its_tiny_run(tmp_path):
    covered = {c for r in RECIPES.values() for c in r.documented} | set(NOT_RUN)
    documented = documented_commands()
    assert documented - covered == set(), "documented commands with no tiny run in RECIPES"
    assert covered - documented == set(), "RECIPES names commands the README and benchmarks.pages no longer give"
    for name, recipe in RECIPES.items():
        modules = {_module(c) for c in recipe.documented}
        assert {argv[0] for argv in recipe.runs(tmp_path)} <= modules, name


@pytest.mark.filterwarnings("ignore:.*found in sys.modules:RuntimeWarning")  # imported already: run again as __main__
@pytest.mark.parametrize("module", sorted({_module(c) for c in documented_commands()}))
def test_every_documented_command_imports_and_explains_its_flags(module, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", [module, "--help"])
    with pytest.raises(SystemExit) as exc:
        runpy.run_module(module, run_name="__main__", alter_sys=False)
    assert exc.value.code == 0
    assert "--" in capsys.readouterr().out


def test_the_quickest_page_measures_in_process_on_a_tiny_budget(tmp_path):
    """physics_checks, whose measuring path once failed on an import its --render-only path never
    reached, in a second or two: the slow tier runs every command as a process."""
    from benchmarks import physics_checks

    before = checkout_files()
    page = tmp_path / "docs" / "physics_measurements.md"
    data = physics_checks.main(["--steps", "20", "--substeps", "1", "--out", str(page)])
    assert data["protocol"]["bang_bang_steps"] == 20 and data["protocol"]["convergence_steps"] == 20
    assert page.read_text() == next(p for p in PAGES if p.page == page.name).render_text(page.parent)
    assert "the first 20 steps of each" in page.read_text()
    assert checkout_files() == before


def checkout_files() -> dict[str, tuple[int, int]]:
    """Every file of the checkout (ignored ones too, such as runs/) with its size and mtime, but for
    .git, the compiled caches (__pycache__, where numba keeps its kernels) and the tools' caches."""
    out = {}
    for root, dirs, files in os.walk(REPO):
        dirs[:] = [d for d in dirs if d not in (".git", "__pycache__", ".ruff_cache", ".pytest_cache")]
        for f in files:
            if root == str(REPO) and f == ".git":  # a worktree's .git file
                continue
            st = os.stat(os.path.join(root, f))
            out[os.path.relpath(os.path.join(root, f), REPO)] = (st.st_size, st.st_mtime_ns)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", list(RECIPES))
def test_documented_command_runs_on_a_tiny_budget_and_writes_only_where_told(name, tmp_path):
    recipe = RECIPES[name]
    before = checkout_files()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    for argv in recipe.runs(tmp_path):
        res = subprocess.run(
            [sys.executable, "-m", *argv], cwd=REPO, env=env, capture_output=True, text=True, timeout=900
        )
        assert res.returncode == 0, f"python -m {shlex.join(argv)} exited {res.returncode}:\n{res.stderr[-3000:]}"
    after = checkout_files()
    changed = sorted(f for f in before.keys() | after.keys() if before.get(f) != after.get(f))
    assert changed == [], f"{name} wrote into the checkout"
    assert any(tmp_path.rglob("*")), f"{name} wrote nothing into its directory"
    docs = tmp_path / "docs"
    for page in (p for p in PAGES if p.page in recipe.pages):
        assert (docs / page.page).read_text() == page.render_text(docs), f"{page.page} is not its data rendered"
    if recipe.check is not None:
        recipe.check(tmp_path)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--seed", "-1"], "--seed must be >= 0, got -1"),
        (["--checkpoint-freq", "0"], "--checkpoint-freq must be >= 1, got 0"),
        (["--timesteps", "0"], "--timesteps must be >= 1, got 0"),
        (["--hyperparams", "missing.yaml"], "--hyperparams missing.yaml: no such file"),
    ],
)
def test_rl_train_refuses_bad_flags_before_any_work(flags, message, tmp_path, capsys):
    from agents.rl import train

    with pytest.raises(SystemExit) as exc:
        train.main(["--algo", "sac", "--out", str(tmp_path / "run"), *flags])
    assert exc.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_reproduction_and_the_leaderboard_refuse_a_file_as_docs(tmp_path, capsys):
    from benchmarks import leaderboard, reproduction

    (tmp_path / "f").write_text("")
    for main, argv in (
        (reproduction.main, ["--docs", str(tmp_path / "f")]),
        (
            leaderboard.main,
            ["--budget", "tiny", "--out", str(tmp_path / "o"), "--publish", "--docs", str(tmp_path / "f")],
        ),
    ):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2 and "is a file, not a directory" in capsys.readouterr().err
