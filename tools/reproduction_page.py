"""Build docs/reproduction.md, the page of verdicts on the paper's claims, from eval results files.

    python tools/reproduction_page.py --results outputs/eval/main/v1/results.json \
        [--results results/FOLDER/results.json.gz ...] [--note-file FILE ...] [--note TEXT ...] \
        --out docs/reproduction.md

Each results.json is read with the episodes.csv beside it (kgtool.evaluate.verdicts); a claim whose models
are in none of the files is written "not measured" with the reason. The notes are paragraphs written under
the heading: a note file's paragraphs are separated by blank lines, and the lines of one paragraph are joined
with spaces. The page names the command line that wrote it, so that it can be rebuilt as it is.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from kgtool.errors import KgtoolError
from kgtool.evaluate.pooling import load_results
from kgtool.evaluate.verdicts import build_rows, render_page
from kgtool.jsonio import read_text


def read_notes(path: Path) -> list[str]:
    """The paragraphs of a note file (blank lines separate them; a paragraph's lines are joined by spaces); a
    missing file, a folder or non-UTF-8 bytes are one KgtoolError line (kgtool.jsonio.read_text)."""
    paragraphs, current = [], []
    for line in read_text(path, "note file").splitlines() + [""]:
        if line.strip():
            current.append(line.strip())
        elif current:
            paragraphs.append(" ".join(current))
            current = []
    return paragraphs


def command_line(args: argparse.Namespace) -> str:
    """The command that writes this page again, with the options as given."""
    parts = ["python", "tools/reproduction_page.py"]
    parts += [a for p in args.results for a in ("--results", str(p))]
    parts += [a for p in args.note_file for a in ("--note-file", str(p))]
    parts += [a for n in args.note for a in ("--note", n)]
    return shlex.join(parts + ["--out", str(args.out)])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", action="append", default=[], type=Path, help="an eval results.json; repeatable")
    ap.add_argument("--out", type=Path, default=Path("docs/reproduction.md"))
    ap.add_argument("--note-file", action="append", default=[], type=Path,
                    help="a file of paragraphs to write under the heading, before any --note; repeatable")
    ap.add_argument("--note", action="append", default=[], help="a paragraph under the heading (what the results "
                                                                "files given do not cover, for instance); repeatable")
    args = ap.parse_args(argv)
    try:
        notes = [n for p in args.note_file for n in read_notes(p)] + args.note
        files = [load_results(p) for p in args.results]
    except KgtoolError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = build_rows(files)
    page = render_page(rows, [str(p) for p in args.results], notes, files, command=command_line(args))
    tmp = args.out.with_name(args.out.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(args.out)  # never a half-written page
    print(f"wrote {args.out}: {len(rows)} rows from {len(files)} results file(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
