"""Write a synthetic GloVe-format text file of the size of glove.840B.300d (2.2M words x 300 dims, ~5.6 GB).

The file has the real format's features that matter to a reader: one token and D space-separated floats per
line, tokens with non-breaking spaces and with ASCII spaces (as in glove.840B), a few duplicate tokens, and
the words the 101-type MJOLNIR vocabulary resolves to (lower-case names and the parts of compound names),
spread over the whole file so that a reader has to go to the end. Values are drawn from a pool of distinct
random vectors so that writing runs at disk speed; the benchmark checks the exported vectors against the
pool (the token's line number picks its pool row).

    python benchmarks/glove_generate.py --out benchmarks/_work/glove_2.2M_300d.txt
    python benchmarks/glove_generate.py --words 100000 --out /tmp/glove_small.txt
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

POOL = 4096


def vocabulary_words() -> list[str]:
    """Tokens the default vocabulary's lookup resolves to in a lower-cased GloVe file."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from kgtool.embeddings.lookup import split_compound
    from kgtool.vocab import DEFAULT_VOCABULARY

    words: list[str] = []
    for t in DEFAULT_VOCABULARY:
        parts = split_compound(t)
        for w in ([t.lower()] if len(parts) == 1 else [p.lower() for p in parts]):
            if w not in words:
                words.append(w)
    if "glass" not in words:  # "Glassbottle" splits into two dictionary words
        words += ["glass", "bottle"]
    return words


def pool_values(dim: int, seed: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    values = rng.normal(0.0, 0.4, size=(POOL, dim))
    return [(" ".join(f"{v:.5g}" for v in row)).encode() for row in values]


def token_for(i: int) -> bytes:
    """The filler token of line i: mostly plain words, some with odd characters like glove.840B's."""
    if i % 50_000 == 7:
        return f"odd\u00a0token{i}".encode()  # non-breaking space inside the token
    if i % 50_000 == 11:
        return f". . {i}".encode()  # ASCII spaces inside the token
    return f"w{i:07d}".encode()


def generate(out: Path, words: int, dim: int, seed: int = 0) -> dict:
    pool = pool_values(dim, seed)
    special = vocabulary_words()
    step = max(1, words // (len(special) + 1))
    placed = {step * (k + 1): w.encode() for k, w in enumerate(special) if step * (k + 1) < words}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".part")
    t0 = time.perf_counter()
    with open(tmp, "wb", buffering=1 << 22) as fh:
        for i in range(words):
            token = placed.get(i) or token_for(i)
            if i % 100_003 == 13 and i > 20:
                token = b"w0000001"  # a duplicate of an earlier token
            fh.write(token + b" " + pool[i % POOL] + b"\n")
            if i and i % 200_000 == 0:
                print(f"  {i:,} lines, {fh.tell() / 1e9:.2f} GB, {time.perf_counter() - t0:.0f} s",
                      file=sys.stderr)
    tmp.replace(out)
    return {"path": str(out), "lines": words, "dim": dim, "bytes": out.stat().st_size,
            "vocabulary_tokens": len(placed), "seconds": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/_work/glove_2.2M_300d.txt"))
    ap.add_argument("--words", type=int, default=2_196_017, help="number of lines (glove.840B: 2,196,017)")
    ap.add_argument("--dim", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    info = generate(args.out, args.words, args.dim, args.seed)
    print(f"wrote {info['path']}: {info['lines']:,} lines x {info['dim']} dims, {info['bytes'] / 1e9:.2f} GB "
          f"in {info['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
