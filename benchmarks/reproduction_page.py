"""Build docs/reproduction.md, the page of verdicts on the paper's claims, from eval results files.

    python benchmarks/reproduction_page.py --results outputs/eval/main/v1/results.json \
        [--results results/FOLDER/results.json.gz ...] [--note TEXT ...] --out docs/reproduction.md

Each results.json is read with the episodes.csv beside it (kgtool.evaluate.verdicts); a claim whose models
are in none of the files is written "not measured" with the reason.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kgtool.errors import KgtoolError
from kgtool.evaluate.verdicts import build_rows, load_results, render_page


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", action="append", default=[], type=Path, help="an eval results.json; repeatable")
    ap.add_argument("--out", type=Path, default=Path("docs/reproduction.md"))
    ap.add_argument("--note", action="append", default=[], help="a paragraph under the heading (what the results "
                                                                "files given do not cover, for instance); repeatable")
    args = ap.parse_args(argv)
    try:
        files = [load_results(p) for p in args.results]
    except KgtoolError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = build_rows(files)
    page = render_page(rows, [str(p) for p in args.results], args.note, files)
    tmp = args.out.with_name(args.out.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(args.out)  # never a half-written page
    print(f"wrote {args.out}: {len(rows)} rows from {len(files)} results file(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
