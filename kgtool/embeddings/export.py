"""``export-glove``: the word-vector table of a vocabulary, from a GloVe file or the embedded offline source.

Writes ``embeddings/<name>/vN/``: ``vocab.txt``, ``embeddings.npy`` (float32 N x D, vocabulary order),
``embeddings.csv`` (type, rule, tokens, source, values), ``embeddings.hdf5`` (SAVN/MJOLNIR layout: one
float64 dataset of shape (D,) per type name), ``cosine.npy`` and ``cosine.png``, and the manifest (source
size and sha256, D, lines read, malformed lines, duplicates, the rule and tokens used for every type).
"""

from __future__ import annotations

import csv
import warnings
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from kgtool import __version__
from kgtool.artifacts import Artifact, ArtifactStore, Build
from kgtool.console import byte_progress
from kgtool.embeddings.config import ExportConfig
from kgtool.embeddings.lookup import (
    MISSING,
    RULE_ORDER,
    Candidate,
    candidates_for,
    describe_tried,
    load_aliases,
    resolve,
    tokens_needed,
)
from kgtool.embeddings.offline import locate_offline, lookup_offline
from kgtool.embeddings.reader import scan_glove
from kgtool.errors import KgtoolError
from kgtool.figures import heatmap
from kgtool.vocab import Vocabulary, load_vocabulary

STAGE = "embeddings"
LOOKUP_VERSION = 1
INLINE_HASH_MIN_BYTES = 64 << 20  # smaller files are simply hashed by the store before reading


@dataclass
class ExportResult:
    """What an export produced (or which existing version it reused)."""

    artifact: Artifact
    reused: bool
    types: tuple[str, ...]
    dim: int
    rule_counts: dict[str, int]
    missing: list[str]
    source: dict[str, Any]
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def embeddings_path(self) -> Path:
        return self.artifact.path / "embeddings.npy"


def load_embeddings(artifact: Artifact) -> tuple[list[str], np.ndarray]:
    """(types in order, float32 N x D table) of an embeddings artifact."""
    types = artifact.file("vocab.txt").read_text(encoding="utf-8").splitlines()
    table = np.load(artifact.file("embeddings.npy"))
    if table.shape[0] != len(types):
        raise KgtoolError(f"artifact {artifact.ref}: embeddings.npy has {table.shape[0]} rows for {len(types)} types")
    return types, table


def _vocabulary(cfg: ExportConfig) -> Vocabulary:
    vocab = load_vocabulary(cfg.vocab)
    extra = []
    for w in cfg.words:
        w = w.strip()
        if not w:
            continue
        if any(c.isspace() for c in w):
            raise KgtoolError(f"--words: {w!r} contains whitespace; give type names like CoffeeMachine")
        if w not in vocab and w not in extra:
            extra.append(w)
    if extra:
        vocab = Vocabulary(tuple(vocab.types) + tuple(extra), source=f"{vocab.source} + --words")
    for t in vocab.types:
        if "/" in t:
            raise KgtoolError(f"{vocab.source}: type {t!r} contains '/', which cannot name an HDF5 dataset")
    return vocab


def export_embeddings(
    cfg: ExportConfig,
    store: ArtifactStore,
    force: bool = False,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> ExportResult:
    """Build (or reuse) the embeddings table of ``cfg``'s vocabulary. Errors are :class:`KgtoolError`."""
    log = log or (lambda _m: None)
    vocab = _vocabulary(cfg)
    aliases = load_aliases(cfg.aliases) if cfg.aliases is not None else {}
    cands: dict[str, list[Candidate]] = {t: candidates_for(t, aliases.get(t)) for t in vocab.types}
    unused_aliases = sorted(set(aliases) - set(vocab.types))
    params = {
        "source": "glove" if cfg.glove is not None else "offline",
        "types": list(vocab.types),
        "words": list(cfg.words),
        "dim": cfg.dim,
        "member": cfg.member,
        "allow_missing": cfg.allow_missing,
        "rule_order": list(RULE_ORDER),
        "lookup_version": LOOKUP_VERSION,
    }
    inputs: dict[str, Path | None] = {"vocab": cfg.vocab, "aliases": cfg.aliases}
    begin = _Begin(store, cfg.artifact_name, params, inputs, force)
    if cfg.glove is None:
        got = _offline_vectors(begin, cands)
    else:
        got = _glove_vectors(begin, Path(cfg.glove), cfg, vocab, cands, progress, log)
    if isinstance(got, ExportResult):
        return got
    table64, rules, missing = _resolve_types(cfg, vocab, cands, got, log)
    table = table64.astype(np.float32)
    cosine = cosine_matrix(table)
    rule_counts = dict(Counter(rules[t]["rule"] for t in vocab.types))
    n, dim, build = len(vocab.types), got.dim, got.build
    with build as workdir:
        _write_files(workdir, vocab, rules, table, table64, cosine, got)
        build.extra.update({
            "source": got.source, "vocabulary": vocab.source, "dim": dim, "types": n, "stats": got.stats,
            "rule_counts": rule_counts, "missing": missing, "unused_aliases": unused_aliases, "rules": rules,
            "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()},
        })
    assert build.artifact is not None
    return ExportResult(build.artifact, False, vocab.types, dim, rule_counts, missing, got.source, got.stats)


@dataclass
class _Begin:
    """What opening the artifact build needs; ``open`` begins it, or gives the version to reuse."""

    store: ArtifactStore
    name: str
    params: dict[str, Any]
    inputs: dict[str, Path | None]
    force: bool

    def open(self) -> Build | ExportResult:
        build = self.store.begin(STAGE, self.name, params=self.params, inputs=self.inputs)
        if build.existing is not None and not self.force:
            return _reused(build.existing)
        return build


@dataclass
class _Vectors:
    """The vectors of the tokens the types use, where each was read, and the source's description."""

    build: Build
    dim: int
    vectors: dict[str, np.ndarray]
    where: dict[str, str]
    source: dict[str, Any]
    stats: dict[str, Any]
    label: str


def _offline_vectors(begin: _Begin, cands: dict[str, list[Candidate]]) -> _Vectors | ExportResult:
    """The wanted tokens' vectors from the embedded offline source."""
    wanted: set[str] = set().union(*(tokens_needed(c) for c in cands.values()))
    src = locate_offline()
    begin.inputs.update({"offline_vectors": src.vectors, "offline_index": src.index})
    build = begin.open()
    if isinstance(build, ExportResult):
        return build
    found, facts = lookup_offline(src, wanted)
    source = {**src.describe(), "dim": facts["dim"]}
    return _Vectors(
        build, facts["dim"], {t: v for t, (_row, v) in found.items()},
        {t: f"row {row}" for t, (row, _v) in found.items()}, source,
        {"rows": facts["rows"], "lines_read": None, "malformed_lines": 0, "duplicates": 0},
        f"offline:{source['package']}",
    )


def _glove_vectors(begin: _Begin, path: Path, cfg: ExportConfig, vocab: Vocabulary,
                   cands: dict[str, list[Candidate]], progress: bool,
                   log: Callable[[str], None]) -> _Vectors | ExportResult:
    """The vectors of the tokens the types resolve to, from one scan of the GloVe file at ``path``.

    A large file the store has not hashed yet is hashed during the scan (one read instead of two), so the
    build begins after it; any other begins first, and a reusable version skips the scan."""
    wanted: set[str] = set().union(*(tokens_needed(c) for c in cands.values()))
    if not path.is_file():
        raise KgtoolError(f"{path}: GloVe file not found" if not path.exists() else f"{path}: not a file")
    st = path.stat()
    begin.inputs["glove"] = path
    digest = begin.store.known_sha256(path)
    inline = digest is None and st.st_size >= INLINE_HASH_MIN_BYTES
    build: Build | ExportResult | None = None
    if not inline:
        if st.st_size == 0:
            raise KgtoolError(f"{path}: empty file (no vectors)")
        build = begin.open()
        if isinstance(build, ExportResult):
            return build
    with byte_progress(progress, f"reading {path.name}") as update:
        scan = scan_glove(path, wanted, dim=cfg.dim, member=cfg.member, compute_sha256=inline, progress=update)
    if inline and scan.sha256:
        begin.store.remember_sha256(path, scan.sha256, stat=st)
    if build is None:
        build = begin.open()
    if isinstance(build, ExportResult):
        return build
    used: set[str] = set()
    for t in vocab.types:
        r = resolve(cands[t], scan.hits)
        if r is not None:
            used.update(r[1])
    # parsed before the notes below: a malformed used line is the one error line, without them
    vectors = {t: scan.vector(t) for t in sorted(used, key=lambda u: scan.hits[u].lineno)}
    source = {"kind": "glove", "path": str(path), "size": st.st_size, "sha256": build.inputs["glove"]["sha256"],
              "compression": scan.compression, "member": scan.member, "dim": scan.dim, "header_line": scan.header}
    stats = {
        "lines_read": scan.lines_read, "vectors_read": scan.vectors_read,
        "malformed_lines": scan.malformed, "malformed_line_examples": scan.malformed_examples,
        "duplicates": scan.duplicates,
        "duplicates_of_used_tokens": {t: scan.duplicate_hits[t] for t in sorted(used) if scan.duplicate_hits[t]},
    }
    if scan.duplicates:
        log(f"{path}: {scan.duplicates} duplicate tokens; the first line of each was kept")
    if scan.malformed:
        log(f"{path}: {scan.malformed} malformed lines skipped (first at line {scan.malformed_examples[0]})")
    return _Vectors(build, scan.dim, vectors, {t: f"line {scan.hits[t].lineno}" for t in used}, source, stats,
                    f"glove:{path.name}")


def _resolve_types(cfg: ExportConfig, vocab: Vocabulary, cands: dict[str, list[Candidate]], got: _Vectors,
                   log: Callable[[str], None]) -> tuple[np.ndarray, dict[str, dict[str, Any]], list[str]]:
    """Every type's vector (the mean of its rule's tokens) and rule; a type without one is an error unless
    --allow-missing, which gives it a zero vector."""
    n = len(vocab.types)
    vectors, where = got.vectors, got.where
    table64 = np.zeros((n, got.dim), dtype=np.float64)
    rules: dict[str, dict[str, Any]] = {}
    missing: list[str] = []
    for i, t in enumerate(vocab.types):
        r = resolve(cands[t], vectors)
        if r is None:
            missing.append(t)
            rules[t] = {"rule": MISSING, "tokens": [], "from": []}
            continue
        rule, toks = r
        table64[i] = np.mean([vectors[k] for k in toks], axis=0)
        rules[t] = {"rule": rule, "tokens": list(toks), "from": [where[k] for k in toks]}
    if missing and not cfg.allow_missing:
        detail = "; ".join(f"{t} (tried {describe_tried(cands[t])})" for t in missing[:5])
        rest = f"; also {', '.join(missing[5:])}" if len(missing) > 5 else ""
        what = cfg.glove if cfg.glove is not None else "offline source"
        hint = " (most types have no vector: is this the right file?)" if len(missing) > n // 2 else ""
        raise KgtoolError(f"{what}: no vector for {len(missing)} of {n} types: {detail}{rest}{hint}. Add them "
                          "to an --aliases file, or pass --allow-missing for zero vectors")
    if missing:
        log(f"no vector for {len(missing)} types (zero vectors, rule 'missing'): {', '.join(missing)}")
    return table64, rules, missing


def _write_files(workdir: Path, vocab: Vocabulary, rules: dict[str, dict[str, Any]], table: np.ndarray,
                 table64: np.ndarray, cosine: np.ndarray, got: _Vectors) -> None:
    """The version's files: vocab.txt, embeddings.npy / .csv / .hdf5, cosine.npy and its heatmap."""
    (workdir / "vocab.txt").write_text("".join(f"{t}\n" for t in vocab.types), encoding="utf-8")
    np.save(workdir / "embeddings.npy", table)
    np.save(workdir / "cosine.npy", cosine)
    _write_csv(workdir / "embeddings.csv", vocab.types, rules, table, got.label)
    _write_hdf5(workdir / "embeddings.hdf5", vocab.types, table64, got.label, got.dim)
    with warnings.catch_warnings():  # a type name in a script the font lacks is drawn as boxes
        warnings.filterwarnings("ignore", message="Glyph .* missing from font")
        heatmap(cosine, vocab.types, vocab.types, workdir / "cosine.png",
                title=f"cosine similarity of the type vectors ({got.label}, D={got.dim})",
                annotate=len(vocab.types) <= 12, cmap="coolwarm", vmin=-1.0, vmax=1.0,
                colorbar_label="cosine similarity", mesh=True)


def _reused(a: Artifact) -> ExportResult:
    m = a.manifest
    return ExportResult(a, True, tuple(m.get("params", {}).get("types", [])), int(m.get("dim", 0)),
                        dict(m.get("rule_counts", {})), list(m.get("missing", [])), dict(m.get("source", {})),
                        dict(m.get("stats", {})))


def cosine_matrix(table: np.ndarray) -> np.ndarray:
    """Type-by-type cosine similarity (float32); a zero vector has similarity 0 with everything."""
    t = np.asarray(table, dtype=np.float64)
    norms = np.linalg.norm(t, axis=1)
    safe = np.where(norms > 0, norms, 1.0)
    unit = t / safe[:, None]
    return (unit @ unit.T).astype(np.float32)


def _fmt(x: np.float32) -> str:
    return np.format_float_positional(x, unique=True, trim="-")


def _write_csv(path: Path, types, rules, table: np.ndarray, source_label: str) -> None:
    dim = table.shape[1]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["type", "rule", "tokens", "source"] + [f"v{k}" for k in range(dim)])
        for i, t in enumerate(types):
            w.writerow([t, rules[t]["rule"], " ".join(rules[t]["tokens"]), source_label]
                       + [_fmt(x) for x in table[i]])


def _write_hdf5(path: Path, types, table64: np.ndarray, source_label: str, dim: int) -> None:
    import h5py  # lazy: h5py

    with h5py.File(path, "w") as f:
        for i, t in enumerate(types):
            f.create_dataset(t, data=table64[i])
        f.attrs["source"] = source_label
        f.attrs["dim"] = dim
        f.attrs["written_by"] = f"kgtool {__version__} export-glove"

