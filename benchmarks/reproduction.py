"""``python -m benchmarks.reproduction [--docs DIR]``: write DIR/reproduction.md, the paper's numbers
beside ours, from what the other benchmarks stored in DIR (rendered by ``benchmarks.reports.reproduction``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.reports.reproduction import REPO, write_reproduction


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.reproduction",
        description="Write DOCS/reproduction.md, the paper's numbers beside ours, from what the other benchmarks "
        "stored in DOCS (a pure render; what is absent is written 'not yet measured').",
    )
    ap.add_argument(
        "--docs", type=Path, default=REPO / "docs", help="the docs dir to read and to write into (default: docs/)"
    )
    args = ap.parse_args(argv)
    if args.docs.exists() and not args.docs.is_dir():
        ap.error(f"--docs {args.docs} is a file, not a directory")
    print(write_reproduction(args.docs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
