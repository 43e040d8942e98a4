"""Write the table of training options in docs/train.md from TrainConfig's option declarations.

    python tools/options_table.py [--check] [--doc docs/train.md]

The table stands between the lines ``<!-- options:begin -->`` and ``<!-- options:end -->``; ``--check`` writes
nothing and exits 1 when the page's table is not what the declarations give (a test runs it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kgtool.train.config import TrainConfig
from kgtool.train.options import options_table

BEGIN, END = "<!-- options:begin -->", "<!-- options:end -->"


def with_table(text: str) -> str:
    """``text`` with the lines between the markers replaced by the generated table."""
    if BEGIN not in text or END not in text:
        raise SystemExit(f"error: the page has no {BEGIN} ... {END} block")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head + BEGIN + "\n" + "\n".join(options_table(TrainConfig)) + "\n" + END + tail


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--doc", type=Path, default=Path("docs/train.md"))
    ap.add_argument("--check", action="store_true", help="exit 1 if the page's table differs; write nothing")
    args = ap.parse_args(argv)
    text = args.doc.read_text(encoding="utf-8")
    new = with_table(text)
    if args.check:
        if new != text:
            print(f"{args.doc}: the options table is not what TrainConfig declares; run python tools/options_table.py")
            return 1
        return 0
    args.doc.write_text(new, encoding="utf-8")
    print(f"wrote the options table of {args.doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
