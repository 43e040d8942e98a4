"""Do two stores hold byte-identical outputs for the same stage versions? (issue 15's refactoring check)

Compares the output hashes in the manifests of every ``STAGE/NAME/vN`` present in both stores (by default the
stages the demo builds: graph, embeddings, scenes, m) and prints one line per differing file, then a total.

    kgtool build-graph --out /tmp/after && kgtool export-glove --out /tmp/after && \
        kgtool scenes generate --out /tmp/after && kgtool build-m --room all --out /tmp/after
    python benchmarks/same_outputs.py OLD_STORE /tmp/after
"""

from __future__ import annotations

import argparse
from pathlib import Path

from kgtool.jsonio import load_json


def outputs(store: Path, stages: list[str]) -> dict[str, dict[str, str]]:
    """``{"stage/name/vN": {file: sha256}}`` of every finished version of the given stages."""
    found = {}
    for stage in stages:
        for manifest in sorted((store / stage).glob("*/v*/manifest.json")):
            data = load_json(manifest)
            ref = manifest.parent.relative_to(store).as_posix()
            found[ref] = {f: o["sha256"] for f, o in data.get("outputs", {}).items()}
    return found


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", type=Path)
    ap.add_argument("after", type=Path)
    ap.add_argument("--stages", default="graph,embeddings,scenes,m")
    args = ap.parse_args()
    stages = args.stages.split(",")
    a, b = outputs(args.before, stages), outputs(args.after, stages)
    same = differ = 0
    for ref in sorted(set(a) & set(b)):
        for f in sorted(set(a[ref]) | set(b[ref])):
            if a[ref].get(f) == b[ref].get(f):
                same += 1
            else:
                differ += 1
                why = "missing in after" if f not in b[ref] else "missing in before" if f not in a[ref] else "hash"
                print(f"differs: {ref}/{f} ({why})")
    only = sorted(set(a) ^ set(b))
    if only:
        print(f"versions in one store only: {', '.join(only)}")
    print(f"{same} of {same + differ} output files identical over {len(set(a) & set(b))} versions")
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())
