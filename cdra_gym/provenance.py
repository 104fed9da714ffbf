"""Which code produced a result: the git revision recorded in every stored result."""

from __future__ import annotations

import subprocess
from pathlib import Path

_REPO = Path(__file__).resolve().parents[1]


def git_revision(repo: str | Path | None = None) -> str:
    """The full git commit of the checkout holding ``repo`` (default: this package's), with
    "-dirty" when tracked files have changes, or "unknown" outside a git checkout."""
    cwd = repo or _REPO

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], cwd=cwd, capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()

    try:
        rev = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (rev or "unknown") + ("-dirty" if rev and dirty else "")
