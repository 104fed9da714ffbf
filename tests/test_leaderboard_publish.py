"""--publish: only a run whose every job finished ok and whose scope is the published board's
replaces it (else --publish-anyway, which says what it replaced), refused before docs/ is touched;
an interrupted publish leaves the published pages and data as they were."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

import benchmarks.leaderboard as lb
import benchmarks.leaderboard_plan as lb_plan
import benchmarks.leaderboard_publish as lb_publish
import benchmarks.leaderboard_runner as lb_runner
from benchmarks.jobs import job_id

TINY = lb_plan.BUDGETS["tiny"]
AGENTS, TASKS = ["hold", "ik-pi"], ["rhombus"]


@pytest.fixture(scope="module")
def board(tmp_path_factory) -> tuple[Path, Path]:
    """(a finished tiny run of hold and ik-pi on rhombus, a docs dir with that run published)."""
    root = tmp_path_factory.mktemp("board")
    out, docs = root / "run", root / "docs"
    lb_runner.run(TINY, out, agents=AGENTS, tasks=TASKS, quiet=True)
    lb_publish.publish(out, docs)  # onto no board: nothing to compare with
    return out, docs


@pytest.fixture
def repo(tmp_path, board, monkeypatch) -> Path:
    """A repository root whose docs/ holds the published tiny board (the CLI publishes into REPO/docs)."""
    shutil.copytree(board[1], tmp_path / "repo" / "docs")
    monkeypatch.setattr(lb, "REPO", tmp_path / "repo")
    return tmp_path / "repo"


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _cli(out: Path, *extra: str, agents=AGENTS, tasks=TASKS, budget="tiny") -> list[str]:
    return ["--budget", budget, "--agents", *agents, "--tasks", *tasks, "--workers", "1", "--out", str(out), *extra]


def test_a_run_with_a_failed_job_is_not_published_unless_forced(tmp_path, repo, break_agent, capsys):
    docs = repo / "docs"
    before = _snapshot(docs)
    break_agent("ik-pi", "no ik-pi today")
    assert lb.main(_cli(tmp_path / "a", "--publish")) == 1
    err = capsys.readouterr().err
    assert f"not published into {docs}: 1 job(s) did not finish ok (eval__ik-pi__rhombus__s0)" in err
    assert "--publish-anyway publishes this run all the same" in err
    assert _snapshot(docs) == before  # not one file of docs/ touched
    assert json.loads((tmp_path / "a" / "leaderboard.json").read_text())["failed"]  # the run's own results are kept

    assert lb.main(_cli(tmp_path / "b", "--publish", "--publish-anyway")) == 1  # a job still failed
    err = capsys.readouterr().err
    assert "replacing the board of tiny budget, 1 seed(s), 2 agent(s), 1 task(s), 2 result(s), 0 failed" in err
    assert "published despite: 1 job(s) did not finish ok (eval__ik-pi__rhombus__s0)" in err
    published = json.loads((docs / "leaderboard" / "leaderboard.json").read_text())
    assert [r["agent"] for r in published["rows"]] == ["hold"] and published["failed"]


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"agents": ["hold"]}, "it lacks 1 of the published board's agents (ik-pi)"),
        ({"agents": [*AGENTS, "ik-bc"]}, "agents not on the published board (ik-bc)"),
        ({"tasks": ["rhombus", "circle"]}, "tasks not on the published board (circle)"),
        ({"budget": "tiny2"}, "budget 'tiny2' where the published board has 'tiny'"),
    ],
)
def test_a_run_of_another_scope_is_refused_before_any_job_runs(tmp_path, repo, monkeypatch, capsys, change, reason):
    monkeypatch.setitem(lb_plan.BUDGETS, "tiny2", dataclasses.replace(TINY, name="tiny2"))
    calls: list[str] = []
    monkeypatch.setattr(lb_runner, "run_job", lambda job: calls.append(job_id(job)))
    before = _snapshot(repo / "docs")
    out = tmp_path / "lb"
    with pytest.raises(SystemExit) as exit_:
        lb.main(_cli(out, "--publish", **change))
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert reason in err and "Nothing ran; --publish-anyway publishes such a run" in err
    assert calls == [] and not out.exists() and _snapshot(repo / "docs") == before


def test_publish_anyway_needs_publish(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        lb.main(_cli(tmp_path / "lb", "--publish-anyway"))
    assert exit_.value.code == 2 and "--publish-anyway needs --publish" in capsys.readouterr().err


def test_publish_refusals_name_every_difference(tmp_path, board):
    _, docs = board
    meta = json.loads((docs / "leaderboard" / "leaderboard.json").read_text())["meta"]
    assert lb_publish.publish_refusals(meta, [], docs) == []
    assert lb_publish.publish_refusals({**meta, "seeds": 3}, [], docs) == ["seeds 3 where the published board has 1"]
    other = {**meta, "max_steps": None, "heldout_duration": 20.0}
    assert lb_publish.publish_refusals(other, [], docs) == [
        "heldout_duration 20.0 where the published board has 0.25",
        "max_steps None where the published board has 40",
    ]
    failed = [{"id": f"eval__x__s{i}"} for i in range(5)]
    assert lb_publish.publish_refusals(meta, failed, docs) == [
        "5 job(s) did not finish ok (eval__x__s0, eval__x__s1, eval__x__s2, ...)"
    ]
    assert lb_publish.publish_refusals(meta, [], tmp_path / "nothing-published") == []
    merged = tmp_path / "merged"  # a board benchmarks.submit merged an outside agent into
    (merged / "leaderboard").mkdir(parents=True)
    board_data = json.loads((docs / "leaderboard" / "leaderboard.json").read_text())
    board_data["meta"] |= {"agents": [*meta["agents"], "mine:make"], "merged": [{"agent": "mine:make"}]}
    (merged / "leaderboard" / "leaderboard.json").write_text(json.dumps(board_data))
    assert lb_publish.publish_refusals(meta, [], merged) == [
        "it lacks 1 of the published board's agents (mine:make; merged by benchmarks.submit: mine:make, "
        "merge them again after)"
    ]
    broken = tmp_path / "docs"
    (broken / "leaderboard").mkdir(parents=True)
    (broken / "leaderboard" / "leaderboard.json").write_text("[]")
    (why,) = lb_publish.publish_refusals(meta, [], broken)
    assert why.startswith("the published board is not a valid record") and "a JSON list" in why


def test_an_interrupted_publish_leaves_the_published_pages_and_data_as_they_were(tmp_path, board, monkeypatch):
    import benchmarks.reports.reproduction as reproduction

    _, template = board
    docs = tmp_path / "docs"
    shutil.copytree(template, docs)
    new = tmp_path / "new"
    lb_runner.run(TINY, new, agents=AGENTS, tasks=TASKS, quiet=True)  # the same scope: another date and wall time
    before = _snapshot(docs)

    def killed(*args, **kwargs):
        raise KeyboardInterrupt  # the last page rendered: every other file is written by now

    monkeypatch.setattr(reproduction, "render_page", killed)
    with pytest.raises(KeyboardInterrupt):
        lb_publish.publish(new, docs)
    assert _snapshot(docs) == before  # nothing replaced, no temporary file left behind
    monkeypatch.undo()

    stale = docs / "leaderboard" / f".all_rhombus.png.4242{lb_publish._STAGED}"  # what a SIGKILL would leave
    stale.write_bytes(b"half a figure")
    (line,) = lb_publish.publish(new, docs)
    assert not stale.exists() and "replacing the board of tiny budget" in line
    assert (docs / "leaderboard" / "leaderboard.json").read_bytes() == (new / "leaderboard.json").read_bytes()
    assert not list(docs.rglob(f"*{lb_publish._STAGED}"))


def test_a_hand_edited_run_record_is_never_published(tmp_path, board):
    out, template = board
    edited, docs = tmp_path / "run", tmp_path / "docs"
    shutil.copytree(out, edited)
    shutil.copytree(template, docs)
    data = json.loads((edited / "leaderboard.json").read_text())
    data["rows"][0]["mse"] = -1.0
    (edited / "leaderboard.json").write_text(json.dumps(data))
    before = _snapshot(docs)
    with pytest.raises(
        ValueError, match=r"nothing published: .*leaderboard.json: row 0 \(hold on rhombus\): mse is -1.0"
    ):
        lb_publish.publish(edited, docs)
    assert _snapshot(docs) == before
