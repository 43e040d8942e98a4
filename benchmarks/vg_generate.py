#!/usr/bin/env python
"""Write a Visual Genome-schema relationships.json of (about) a given size, for benchmarking build-graph.

The records look like VG v1.2 / v1.4 (``image_id``, ``relationship_id``, ``synsets``, boxes, ``name`` or
``names``): indoor-scene relations from kgtool's demo tables, and - like the real VG, where most names are
not AI2-THOR types - a majority of relationships between names drawn from a large Zipf-distributed pool of
other words, so that the reader also sees tens of thousands of distinct names. Deterministic for a seed.
The file is written as it is generated (bounded memory).

    python benchmarks/vg_generate.py --size-mb 700 --out benchmarks/_work/vg_700mb.json
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from kgtool.graph.demo import SceneSampler

SYLLABLES = ("ba", "ko", "ri", "tan", "mel", "so", "dra", "pi", "lu", "ven", "cor", "na", "te", "gul", "fi", "zo",
             "ar", "ent", "ol", "us", "mi", "qua", "ste", "ro")


def other_names(n: int, seed: int) -> tuple[str, ...]:
    """``n`` distinct made-up object names (one or two words), most frequent first."""
    rng = random.Random(seed)
    names: list[str] = []
    seen: set[str] = set()
    while len(names) < n:
        word = "".join(rng.choice(SYLLABLES) for _ in range(rng.randint(1, 3)))
        if rng.random() < 0.3:
            word = word + " " + "".join(rng.choice(SYLLABLES) for _ in range(rng.randint(1, 2)))
        if word not in seen:
            seen.add(word)
            names.append(word)
    return tuple(names)


def generate(path: Path, size_mb: float, seed: int = 0, distinct: int = 60000, noise: float = 0.75) -> dict:
    target = int(size_mb * (1 << 20))
    sampler = SceneSampler(seed, noise=noise)
    pool = other_names(distinct, seed)
    rng = random.Random(seed + 1)

    # the sampler draws "other" names with rng.choice(self.other): give it a Zipf-skewed view of the pool
    class Skewed:
        def __len__(self):
            return len(pool)

        def __getitem__(self, i):
            return pool[min(len(pool) - 1, int(len(pool) * rng.random() ** 3))]

    sampler.other = Skewed()
    path.parent.mkdir(parents=True, exist_ok=True)
    written = 0
    images = rels = 0
    t0 = time.perf_counter()
    tmp = path.with_suffix(path.suffix + ".part")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write("[")
        while written < target:
            images += 1
            rec = sampler.image(images, schema="v1.4" if images % 3 == 0 else "v1.2", size=(5, 40))
            rels += len(rec["relationships"])
            text = ("," if images > 1 else "") + json.dumps(rec)
            fh.write(text)
            written += len(text)
        fh.write("]")
    tmp.replace(path)
    return {"path": str(path), "bytes": path.stat().st_size, "images": images, "relationships": rels,
            "seconds": round(time.perf_counter() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size-mb", type=float, default=700.0, help="approximate file size in MiB (default 700)")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/_work/vg_700mb.json"), help="file to write")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--distinct-names", type=int, default=60000, help="size of the pool of non-vocabulary names")
    args = ap.parse_args()
    print(json.dumps(generate(args.out, args.size_mb, args.seed, args.distinct_names)))


if __name__ == "__main__":
    main()
