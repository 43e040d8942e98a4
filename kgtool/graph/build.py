"""The ``build-graph`` stage: Visual Genome relationships -> a pruned knowledge graph over the vocabulary.

Pipeline: resolve the inputs (explicit paths, else ``./data/vg/``, else the bundled demo corpus) -> load and
check the small inputs (vocabulary, alias files, overrides, reference) -> begin the artifact build (reuse an
identical version) -> stream the relationships once, counting (subject type, canonical predicate, object
type) -> write every output inside the build folder, which becomes ``graph/<name>/vN`` in one rename.

Call :func:`build_graph` from Python; ``kgtool build-graph`` is a thin wrapper over it.
"""

from __future__ import annotations

import csv
import gc
import json
from operator import itemgetter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.console import ProgressDisplay
from kgtool.errors import KgtoolError
from kgtool.graph.aliases import AliasTable, load_aliases
from kgtool.graph.compare import compare_adjacency, load_reference
from kgtool.graph.names import Match, NameMapper, load_overrides, normalise
from kgtool.graph.vg_reader import FastPathUnavailable, ReadPosition, image_id, iter_record_texts, iter_records
from kgtool.vocab import Vocabulary, load_vocabulary

STAGE = "graph"
BUNDLED_DIR = Path(__file__).resolve().parent.parent / "data" / "vg"
DEMO_RELATIONSHIPS = BUNDLED_DIR / "demo_relationships.json.gz"
DEMO_OBJECT_ALIASES = BUNDLED_DIR / "demo_object_alias.txt"
DEMO_PREDICATE_ALIASES = BUNDLED_DIR / "demo_relationship_alias.txt"
RELATIONSHIP_NAMES = ("relationships.json", "relationships.json.gz", "relationships.json.zip")
OBJECT_ALIAS_NAMES = ("object_alias.txt",)
PREDICATE_ALIAS_NAMES = ("relationship_alias.txt", "predicate_alias.txt")
UNMATCHED_NAMES_KEPT = 1000


@dataclass(frozen=True)
class GraphConfig:
    """Everything ``build-graph`` needs; written whole into the manifest."""

    relationships: Path | None = None
    """VG relationships.json / .json.gz / .json.zip; None: ./data/vg/relationships.json[.gz|.zip], else the
    bundled demo corpus."""
    objects: Path | None = None
    """Optional VG objects.json[.gz|.zip]: adds per-name object counts to mapping.csv (read only if given)."""
    object_aliases: Path | None = None
    """VG object_alias.txt; None: ./data/vg/object_alias.txt, the demo aliases for the demo corpus, else none."""
    predicate_aliases: Path | None = None
    """VG relationship_alias.txt (= predicate_alias.txt); None: looked up like object_aliases."""
    vocab: Path | None = None
    """Vocabulary file (.txt / .json); None: MJOLNIR's 101 types in MJOLNIR's node order."""
    mapping_overrides: Path | None = None
    """Overrides file forcing / forbidding name -> type matches (format in kgtool.graph.names.Overrides)."""
    predicates: tuple[str, ...] = ()
    """Only count these canonical predicates (after normalisation and aliasing); empty: all predicates."""
    threshold: int = 5
    """An edge exists where the weighted count (summed over predicates) is >= threshold (MJOLNIR: 5)."""
    symmetric: bool = False
    """Symmetrise: counts of a->b and b->a are added before thresholding (the diagonal is not doubled)."""
    self_loops: bool = True
    """Keep self-loops (a type related to itself, "plate on plate"); False zeroes the diagonal."""
    fuzzy: bool = False
    """Also try a fuzzy spelling match for names no other rule matched (off by default)."""
    head_nouns: bool = False
    """Also match multi-word names by their trailing words ("coffee mug" -> Mug; off by default)."""
    reference: Path | None = None
    """Reference adjacency (.npy / .csv, same node order) to compare the binary graph with."""
    name: str = "default"
    """Artifact name: the version lands in <out>/graph/<name>/vN/."""
    data_dir: Path = Path("data/vg")
    """Where the default inputs are looked for before falling back to the bundled demo corpus."""


@dataclass(frozen=True)
class ResolvedInputs:
    """The files a build actually reads, and where each came from."""

    relationships: Path
    objects: Path | None
    object_aliases: Path | None
    predicate_aliases: Path | None
    source: str  # "explicit", "data_dir" or "demo"
    notes: tuple[str, ...] = ()

    @property
    def is_demo(self) -> bool:
        return self.source == "demo"


@dataclass
class GraphResult:
    """What a build returns: the artifact version, whether it was reused, and its statistics."""

    artifact: Artifact
    reused: bool
    stats: dict
    inputs: ResolvedInputs
    reference: dict | None = None


@dataclass
class Counts:
    """The single pass over the relationships."""

    triples: dict[tuple[int, int, int], int]
    predicates: list[str]  # canonical predicate per predicate id
    name_matches: dict[str, Match]  # raw VG name -> match by name alone
    name_occurrences: dict[str, int]  # raw VG name -> occurrences as a relationship end
    synset_matches: dict[tuple[str, str], Match]  # (raw name, synset) -> match, for names no name rule matched
    synset_occurrences: dict[tuple[str, str], int]  # only for (name, synset) that matched
    object_occurrences: dict[str, int]
    images: int = 0
    relationships: int = 0
    matched: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    raw_predicates: int = 0


def find_default(folder: Path, names: tuple[str, ...]) -> Path | None:
    for n in names:
        p = folder / n
        if p.is_file():
            return p
    return None


def resolve_inputs(cfg: GraphConfig) -> ResolvedInputs:
    """Explicit paths win; then ``cfg.data_dir``; then the bundled demo corpus (relationships and aliases)."""
    notes: list[str] = []
    if cfg.relationships is not None:
        rel, source = Path(cfg.relationships), "explicit"
    else:
        rel = find_default(Path(cfg.data_dir), RELATIONSHIP_NAMES)
        if rel is not None:
            source = "data_dir"
        else:
            rel, source = DEMO_RELATIONSHIPS, "demo"
            notes.append(
                f"no relationships file in {cfg.data_dir}/; using the bundled DEMO corpus (synthetic, written by"
                f" kgtool) - see data/vg/README.md for the real Visual Genome files"
            )

    def alias(explicit: Path | None, names: tuple[str, ...], demo: Path, what: str) -> Path | None:
        if explicit is not None:
            return Path(explicit)
        if source == "demo":
            return demo
        found = find_default(Path(cfg.data_dir), names)
        if found is None:
            notes.append(f"no {what} alias file given or in {cfg.data_dir}/ ({names[0]}); {what} aliases not applied")
        return found

    oa = alias(cfg.object_aliases, OBJECT_ALIAS_NAMES, DEMO_OBJECT_ALIASES, "object")
    pa = alias(cfg.predicate_aliases, PREDICATE_ALIAS_NAMES, DEMO_PREDICATE_ALIASES, "predicate")
    objects = Path(cfg.objects) if cfg.objects is not None else None
    return ResolvedInputs(rel, objects, oa, pa, source, tuple(notes))


def _check_file(path: Path | None, what: str) -> None:
    if path is None:
        return
    if not path.exists():
        raise KgtoolError(f"{path}: {what} not found")
    if not path.is_file():
        raise KgtoolError(f"{path}: {what} is not a file")
    try:
        with open(path, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise KgtoolError(f"{path}: cannot read {what} ({exc.strerror})") from None


class PredicateCanon:
    """Raw VG predicate -> canonical predicate (normalised, then the alias group's first term)."""

    def __init__(self, aliases: AliasTable):
        self.aliases = aliases

    def __call__(self, raw: str) -> str:
        p = normalise(raw)
        return self.aliases.canonical.get(p, p)


class _FastPathFailed(Exception):
    """The fast path met something it does not handle; the exact reader takes over."""


def _struct_decoder():
    """A msgspec decoder for one image record that reads only the fields build-graph needs (None if absent)."""
    try:
        import msgspec
    except ImportError:  # pragma: no cover - msgspec is a dependency; the exact reader still works without it
        return None

    # defstruct, not class bodies: this module's postponed annotations could not see local classes
    end = msgspec.defstruct("End", [("name", Optional[str], None), ("names", Optional[list], None),
                                    ("synsets", Optional[list], None)], gc=False)
    rel = msgspec.defstruct("Rel", [("predicate", str), ("subject", end), ("object", end)], gc=False)
    image = msgspec.defstruct("Image", [("relationships", list[rel])], gc=False)
    return msgspec.json.Decoder(image).decode


def count_relationships(
    path: Path,
    mapper: NameMapper,
    canon: PredicateCanon,
    predicate_filter: frozenset[str] | None,
    on_progress: Callable[[int, int], None] | None = None,
    fast: bool = True,
) -> Counts:
    """One streaming pass over a VG relationships file; raises KgtoolError naming the record at fault.

    The fast path splits the file into image records itself and decodes each with msgspec, reading only the
    names, synsets and predicates. Anything it does not expect (a malformed file, an unusual layout) makes it
    give up, and the exact path - the stdlib C decoder, one record at a time - reads the file from the start
    and names the record at fault. Both give identical counts.
    """
    decode = _struct_decoder() if fast else None
    if decode is not None:
        try:
            return _count(path, mapper, canon, predicate_filter, on_progress, decode)
        except _FastPathFailed:
            pass
    return _count(path, mapper, canon, predicate_filter, on_progress, None)


def _count(path, mapper, canon, predicate_filter, on_progress, decode) -> Counts:
    v = len(mapper.types)
    names: dict[str, list] = {}  # raw VG name -> [type index (-1: none), occurrences, Match]
    synset_idx: dict[str, int] = {}  # synset -> type index of its lemma (-1: none)
    synset_info: dict[str, Match] = {}
    syn_matches: dict[tuple[str, str], Match] = {}
    syn_occ: dict[tuple[str, str], int] = {}
    pred_idx: dict[str, int] = {}
    pred_ids: dict[str, int] = {}
    pred_names: list[str] = []
    triples: dict[int, int] = {}
    n_images = n_rel = n_matched = 0
    skip_s = skip_o = skip_both = skip_pred = 0
    where = ReadPosition()

    def new_name(raw: str) -> list:
        m = mapper.map(normalise(raw))
        entry = names[raw] = [m.index, 0, m]
        return entry

    def by_synset(raw: str, syn: str, i: int) -> int:
        """A name no rule matched, whose occurrence has synset ``syn`` (``i``: its cached lemma match, -2 if not
        looked up yet): the synset may still match, unless the overrides forbid the name on that type."""
        if i == -2:
            m = mapper.synset_match(syn)
            synset_info[syn] = m
            synset_idx[syn] = i = m.index
        if i < 0:
            return -1
        key = (raw, syn)
        m = syn_matches.get(key)
        if m is None:
            m = syn_matches[key] = synset_info[syn] if mapper.allowed(normalise(raw), i) else Match(-1, "forbidden")
        if m.index < 0:
            return -1
        syn_occ[key] = syn_occ.get(key, 0) + 1
        return i

    def new_predicate(raw: str) -> int:
        if not isinstance(raw, str):
            raise TypeError("predicate is not a string")
        c = canon(raw)
        if predicate_filter is not None and c not in predicate_filter:
            pid = -1
        else:
            pid = pred_ids.get(c)
            if pid is None:
                pid = pred_ids[c] = len(pred_names)
                pred_names.append(c)
        pred_idx[raw] = pid
        return pid

    names_get = names.get
    syn_get = synset_idx.get
    pred_get = pred_idx.get
    tri_get = triples.get
    ends = itemgetter("subject", "object", "predicate")
    gc_was_enabled = gc.isenabled()
    gc.disable()  # the loop makes no reference cycles; collections would only rescan the records
    try:
        if decode is not None:
            try:
                texts = iter_record_texts(path, on_progress=on_progress)
                for text in texts:
                    try:
                        rels = decode(text).relationships
                    except Exception:  # noqa: BLE001 - any surprise: the exact reader re-reads and explains
                        raise _FastPathFailed from None
                    n_images += 1
                    try:
                        # The same steps as the exact path's loop below, written out twice on purpose: this
                        # runs once per relationship (tens of millions), here on msgspec structs, there on
                        # dicts, and a shared per-relationship function would add a call to every one.
                        for rel in rels:
                            s = rel.subject
                            o = rel.object
                            p = rel.predicate
                            sn = s.name or s.names[0]
                            on = o.name or o.names[0]
                            e = names_get(sn) or new_name(sn)
                            e[1] += 1
                            si = e[0]
                            e = names_get(on) or new_name(on)
                            e[1] += 1
                            oi = e[0]
                            if si < 0:
                                ss = s.synsets
                                if ss:
                                    si = syn_get(ss[0], -2)
                                    if si != -1:
                                        si = by_synset(sn, ss[0], si)
                            if oi < 0:
                                ss = o.synsets
                                if ss:
                                    oi = syn_get(ss[0], -2)
                                    if oi != -1:
                                        oi = by_synset(on, ss[0], oi)
                            pid = pred_get(p)
                            if pid is None:
                                pid = new_predicate(p)
                            if si < 0 or oi < 0:
                                if si < 0 and oi < 0:
                                    skip_both += 1
                                elif si < 0:
                                    skip_s += 1
                                else:
                                    skip_o += 1
                            elif pid < 0:
                                skip_pred += 1
                            else:
                                key = (pid * v + si) * v + oi
                                triples[key] = tri_get(key, 0) + 1
                                n_matched += 1
                    except Exception:  # noqa: BLE001
                        raise _FastPathFailed from None
                    n_rel += len(rels)
            except FastPathUnavailable:
                raise _FastPathFailed from None
        else:
            for rec in iter_records(path, "relationships", on_progress=on_progress, position=where):
                n_images += 1
                rels = rec["relationships"]
                try:
                    for rel in rels:
                        s, o, p = ends(rel)
                        sn = s.get("name") or s["names"][0]
                        on = o.get("name") or o["names"][0]
                        e = names_get(sn) or new_name(sn)
                        e[1] += 1
                        si = e[0]
                        e = names_get(on) or new_name(on)
                        e[1] += 1
                        oi = e[0]
                        if si < 0:
                            ss = s.get("synsets")
                            if ss:
                                si = syn_get(ss[0], -2)
                                if si != -1:
                                    si = by_synset(sn, ss[0], si)
                        if oi < 0:
                            ss = o.get("synsets")
                            if ss:
                                oi = syn_get(ss[0], -2)
                                if oi != -1:
                                    oi = by_synset(on, ss[0], oi)
                        pid = pred_get(p)
                        if pid is None:
                            pid = new_predicate(p)
                        if si < 0 or oi < 0:
                            if si < 0 and oi < 0:
                                skip_both += 1
                            elif si < 0:
                                skip_s += 1
                            else:
                                skip_o += 1
                        elif pid < 0:
                            skip_pred += 1
                        else:
                            key = (pid * v + si) * v + oi
                            triples[key] = tri_get(key, 0) + 1
                            n_matched += 1
                except (KeyError, TypeError, AttributeError, IndexError) as exc:
                    raise _diagnose(path, rec, where.record, exc) from None
                n_rel += len(rels)
    finally:
        if gc_was_enabled:
            gc.enable()
    if n_rel == 0:
        raise KgtoolError(
            f"{path}: empty corpus: {n_images} image records and no relationships"
        )
    decoded: dict[tuple[int, int, int], int] = {}
    for key, n in triples.items():
        rest, oi = divmod(key, v)
        pid, si = divmod(rest, v)
        decoded[(si, pid, oi)] = n
    return Counts(
        triples=decoded, predicates=pred_names, name_matches={k: e[2] for k, e in names.items()},
        name_occurrences={k: e[1] for k, e in names.items()},
        synset_matches=syn_matches, synset_occurrences=syn_occ, object_occurrences={}, images=n_images,
        relationships=n_rel, matched=n_matched, raw_predicates=len(pred_idx),
        skipped={"subject_unmatched": skip_s, "object_unmatched": skip_o, "both_unmatched": skip_both,
                 "predicate_filtered": skip_pred},
    )


def _diagnose(path: Path, rec: dict, record: int, exc: Exception) -> KgtoolError:
    """Find the first malformed relationship of an image record and say precisely what it lacks."""
    for k, rel in enumerate(rec["relationships"]):
        err = _record_error(path, rec, record, k, rel, exc)
        if err is not None:
            return err
    return KgtoolError(f"{path}: image record {record} (image id {image_id(rec)}) is malformed"
                       f" ({type(exc).__name__}: {exc})")


def _record_error(path: Path, rec: dict, record: int, k: int, rel: object, exc: Exception) -> KgtoolError | None:
    """What a malformed relationship lacks; None when this one is well-formed."""
    where = f"image record {record} (image id {image_id(rec)}), relationship {k + 1}"
    if not isinstance(rel, dict):
        return KgtoolError(f"{path}: {where} is not a JSON object")
    for key in ("subject", "object", "predicate"):
        if key not in rel:
            return KgtoolError(f"{path}: {where} is missing the required key '{key}'")
    if not isinstance(rel["predicate"], str):
        return KgtoolError(f"{path}: {where}: 'predicate' is not a string")
    for key in ("subject", "object"):
        end = rel[key]
        if not isinstance(end, dict):
            return KgtoolError(f"{path}: {where}: '{key}' is not a JSON object")
        name = end.get("name")
        names = end.get("names")
        if not name and not (isinstance(names, list) and names and isinstance(names[0], str) and names[0]):
            return KgtoolError(f"{path}: {where}: '{key}' has neither a 'name' nor a non-empty 'names' list")
        if name is not None and not isinstance(name, str):
            return KgtoolError(f"{path}: {where}: '{key}.name' is not a string")
        if not name and not isinstance(names[0], str):
            return KgtoolError(f"{path}: {where}: '{key}.names' holds a non-string")
        syns = end.get("synsets")
        if syns is not None and not (isinstance(syns, list) and all(isinstance(x, str) for x in syns)):
            return KgtoolError(f"{path}: {where}: '{key}.synsets' is not a list of strings")
    return None


def count_objects(path: Path, on_progress: Callable[[int, int], None] | None = None) -> tuple[dict[str, int], int]:
    """Occurrences of every raw object name in a VG objects.json (``names`` list, or ``name``)."""
    occ: dict[str, int] = {}
    n = 0
    where = ReadPosition()
    for rec in iter_records(path, "objects", on_progress=on_progress, position=where):
        for k, obj in enumerate(rec["objects"]):
            try:
                names = obj.get("names") or [obj["name"]]
                for nm in names:
                    occ[nm] = occ.get(nm, 0) + 1
                n += 1
            except (KeyError, TypeError, AttributeError) as exc:
                raise KgtoolError(
                    f"{path}: image record {where.record} (image id {image_id(rec)}), object {k + 1} has neither"
                    f" 'names' nor 'name' ({type(exc).__name__})"
                ) from None
    return occ, n


# ----------------------------------------------------------------------------- the stage

def build_graph(
    cfg: GraphConfig,
    store: ArtifactStore | None = None,
    force: bool = False,
    progress: bool = False,
) -> GraphResult:
    """Build (or reuse) ``graph/<cfg.name>/vN``. Raises KgtoolError on any bad input, leaving no version.

    ``result.inputs.notes`` says which defaults were used (data/vg/ or the demo corpus, missing alias files);
    the CLI prints them after the build so that a bad input stays one line.
    """
    store = store if store is not None else ArtifactStore()
    if not isinstance(cfg.threshold, int) or cfg.threshold < 1:
        raise KgtoolError(f"--threshold must be an integer >= 1 (got {cfg.threshold})")
    inputs = resolve_inputs(cfg)
    _check_file(inputs.relationships, "relationships file")
    _check_file(inputs.objects, "objects file")
    _check_file(inputs.object_aliases, "object alias file")
    _check_file(inputs.predicate_aliases, "predicate alias file")
    vocab = load_vocabulary(cfg.vocab)
    obj_aliases = load_aliases(inputs.object_aliases)
    pred_aliases = load_aliases(inputs.predicate_aliases)
    overrides = load_overrides(cfg.mapping_overrides, vocab.types)
    reference = load_reference(cfg.reference, vocab.types) if cfg.reference is not None else None
    canon = PredicateCanon(pred_aliases)
    predicate_filter = frozenset(canon(p) for p in cfg.predicates if normalise(p)) if cfg.predicates else None
    if cfg.predicates and not predicate_filter:
        raise KgtoolError("--predicates: no predicate given")

    params = {
        "threshold": cfg.threshold,
        "symmetric": cfg.symmetric,
        "self_loops": cfg.self_loops,
        "fuzzy": cfg.fuzzy,
        "head_nouns": cfg.head_nouns,
        "predicates": sorted(predicate_filter) if predicate_filter else None,
        "vocabulary": vocab.source,
        "vocabulary_types": len(vocab),
        "vocabulary_sha256": _sha_text("\n".join(vocab.types)),
        "source": inputs.source,
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()},
    }
    # the config's own paths are recorded for the reader but must not defeat reuse by themselves
    fp_params = {k: v for k, v in params.items() if k != "config"}
    build = store.begin(
        STAGE, cfg.name, params=fp_params,
        inputs={
            "relationships": inputs.relationships, "objects": inputs.objects,
            "object_aliases": inputs.object_aliases, "predicate_aliases": inputs.predicate_aliases,
            "vocab": cfg.vocab, "mapping_overrides": cfg.mapping_overrides, "reference": cfg.reference,
        },
    )
    if build.existing is not None and not force:
        stats = json.loads(build.existing.file("stats.json").read_text(encoding="utf-8"))
        return GraphResult(build.existing, True, stats, inputs, stats.get("reference"))
    build.params = params  # the manifest shows the full config; the fingerprint stays as computed

    mapper = NameMapper(vocab.types, obj_aliases, overrides, fuzzy=cfg.fuzzy, head_nouns=cfg.head_nouns)
    with ProgressDisplay(progress) as bar:
        task = bar.bytes_task(f"reading {inputs.relationships.name}")
        counts = count_relationships(inputs.relationships, mapper, canon, predicate_filter, on_progress=task)
        if inputs.objects is not None:
            task = bar.bytes_task(f"reading {inputs.objects.name}")
            counts.object_occurrences, _ = count_objects(inputs.objects, on_progress=task)

    result = assemble(counts, vocab, mapper, cfg)
    comparison = compare_adjacency(result["adjacency"], reference, vocab.types) if reference is not None else None
    stats = result["stats"]
    stats["inputs"] = {
        "source": inputs.source,
        "relationships": str(inputs.relationships),
        "objects": str(inputs.objects) if inputs.objects else None,
        "object_aliases": str(inputs.object_aliases) if inputs.object_aliases else None,
        "object_alias_groups": len(obj_aliases),
        "predicate_aliases": str(inputs.predicate_aliases) if inputs.predicate_aliases else None,
        "predicate_alias_groups": len(pred_aliases),
        "mapping_overrides": str(cfg.mapping_overrides) if cfg.mapping_overrides else None,
        "demo": inputs.is_demo,
    }
    if comparison is not None:
        stats["reference"] = {"path": str(cfg.reference), **{k: v for k, v in comparison.items()
                                                             if k != "rows_differing_most"}}
    with build as workdir:
        write_outputs(workdir, result, vocab, cfg, comparison)
        build.extra["stats"] = {k: stats[k] for k in ("nodes", "edges", "self_loops", "relationships")}
        if inputs.is_demo:
            build.extra["demo"] = "built from kgtool's bundled synthetic demo corpus, not from Visual Genome"
    assert build.artifact is not None
    return GraphResult(build.artifact, False, stats, inputs, comparison)


def _sha_text(text: str) -> str:
    import hashlib

    return hashlib.sha256(text.encode()).hexdigest()


def assemble(counts: Counts, vocab: Vocabulary, mapper: NameMapper, cfg: GraphConfig) -> dict:
    """Matrices, mapping rows and statistics from the counts (pure; no files)."""
    v = len(vocab)
    weighted = np.zeros((v, v), dtype=np.int64)
    for (si, _pid, oi), n in counts.triples.items():
        weighted[si, oi] += n
    if cfg.symmetric:
        weighted = weighted + weighted.T - np.diag(np.diag(weighted))
    if not cfg.self_loops:
        np.fill_diagonal(weighted, 0)
    adjacency = (weighted >= cfg.threshold).astype(np.int64)

    # mapping rows: (type, normalised VG name, rule) -> occurrences, objects occurrences, detail
    rows: dict[tuple[int, str, str], list] = {}
    unmatched: dict[str, int] = {}
    synset_hits: dict[str, int] = {}
    for (raw, syn), n in counts.synset_occurrences.items():
        synset_hits[raw] = synset_hits.get(raw, 0) + n
    for raw, n in counts.name_occurrences.items():
        m = counts.name_matches.get(raw)
        name = normalise(raw)
        if m is not None and m.index >= 0:
            row = rows.setdefault((m.index, name, m.rule), [0, 0, m.detail])
            row[0] += n
        else:
            left = n - synset_hits.get(raw, 0)
            if left > 0:
                unmatched[name] = unmatched.get(name, 0) + left
    for (raw, syn), m in counts.synset_matches.items():
        if m.index < 0:
            continue
        row = rows.setdefault((m.index, normalise(raw), m.rule), [0, 0, ""])
        row[0] += counts.synset_occurrences.get((raw, syn), 0)
        if m.detail and m.detail not in row[2].split("; "):
            row[2] = "; ".join(x for x in (row[2], m.detail) if x)
    object_unmatched: dict[str, int] = {}
    for raw, n in counts.object_occurrences.items():
        name = normalise(raw)
        m = counts.name_matches.get(raw) or mapper.map(name)
        if m.index >= 0:
            row = rows.setdefault((m.index, name, m.rule), [0, 0, m.detail])
            row[1] += n
        else:
            object_unmatched[name] = object_unmatched.get(name, 0) + n
    mapping = sorted(
        ((vocab.types[i], name, rule, occ, obj, detail) for (i, name, rule), (occ, obj, detail) in rows.items()),
        key=lambda r: (vocab.index(r[0]), -r[3], -r[4], r[1]),
    )
    matched_types = {r[0] for r in mapping if r[3] > 0 or r[4] > 0}
    unmatched_types = [t for t in vocab.types if t not in matched_types]

    edges = int(adjacency.sum())
    out_deg = adjacency.sum(axis=1)
    in_deg = adjacency.sum(axis=0)
    undirected = ((adjacency + adjacency.T) > 0)
    np.fill_diagonal(undirected, False)
    isolated = [vocab.types[i] for i in range(v) if not undirected[i].any() and not adjacency[i, i]]
    rule_counts: dict[str, int] = {}
    for r in mapping:
        rule_counts[r[2]] = rule_counts.get(r[2], 0) + r[3]
    stats = {
        "nodes": v,
        "edges": edges,
        "self_loops": int(np.trace(adjacency)),
        "isolated_nodes": len(isolated),
        "isolated": isolated,
        "degree": {
            "out": _summary(out_deg), "in": _summary(in_deg),
            "zero_out_degree_rows": int((out_deg == 0).sum()),
        },
        "weighted_total": int(weighted.sum()),
        "threshold": cfg.threshold,
        "symmetric": cfg.symmetric,
        "self_loops_kept": cfg.self_loops,
        "images": counts.images,
        "relationships": {
            "read": counts.relationships,
            "matched": counts.matched,
            "skipped": dict(counts.skipped),
        },
        "predicates": {"raw": counts.raw_predicates, "canonical_counted": len(counts.predicates)},
        "names": {
            "distinct_raw": len(counts.name_occurrences),
            "mapped_rows": len(mapping),
            "occurrences_by_rule": dict(sorted(rule_counts.items(), key=lambda kv: -kv[1])),
            "unmatched_distinct": len(unmatched),
        },
        "unmatched_types": unmatched_types,
    }
    top_unmatched = sorted(unmatched.items(), key=lambda kv: (-kv[1], kv[0]))[:UNMATCHED_NAMES_KEPT]
    return {
        "weighted": weighted, "adjacency": adjacency, "mapping": mapping, "stats": stats,
        "unmatched_names": top_unmatched, "object_unmatched": object_unmatched, "counts": counts,
        "unmatched_types": unmatched_types,
    }


def _summary(deg: np.ndarray) -> dict:
    return {"min": int(deg.min()), "mean": round(float(deg.mean()), 4), "median": float(np.median(deg)),
            "max": int(deg.max())}


def write_outputs(workdir: Path, result: dict, vocab: Vocabulary, cfg: GraphConfig, comparison: dict | None) -> None:
    """Every file of the version folder."""
    types = vocab.types
    adjacency, weighted, counts = result["adjacency"], result["weighted"], result["counts"]
    np.save(workdir / "adjacency.npy", adjacency)
    np.save(workdir / "adjacency_weighted.npy", weighted)
    (workdir / "objects.txt").write_text("\n".join(types) + "\n", encoding="utf-8")
    with open(workdir / "adjacency.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["subject\\object", *types])
        for i, t in enumerate(types):
            w.writerow([t, *adjacency[i].tolist()])
    triples = sorted(counts.triples.items(), key=lambda kv: (-kv[1], kv[0][0], counts.predicates[kv[0][1]], kv[0][2]))
    with open(workdir / "edges.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["subject", "predicate", "object", "count"])
        for (si, pid, oi), n in triples:
            w.writerow([types[si], counts.predicates[pid], types[oi], n])
    with open(workdir / "mapping.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["type", "vg_name", "rule", "occurrences", "object_occurrences", "detail"])
        w.writerows(result["mapping"])
    with open(workdir / "unmatched_names.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["vg_name", "occurrences"])
        w.writerows(result["unmatched_names"])
    (workdir / "unmatched_types.txt").write_text(
        "# vocabulary types that no Visual Genome name matched (add them with --mapping-overrides)\n"
        + "".join(t + "\n" for t in result["unmatched_types"]), encoding="utf-8")
    _write_graphml(workdir / "graph.graphml", adjacency, weighted, counts, types, cfg.symmetric)
    stats = dict(result["stats"])
    (workdir / "stats.json").write_text(json.dumps(stats, indent=2) + "\n", encoding="utf-8")
    if comparison is not None:
        (workdir / "reference.json").write_text(
            json.dumps({"reference": str(cfg.reference), **comparison}, indent=2) + "\n", encoding="utf-8")
    from kgtool.figures import heatmap

    heatmap(adjacency, types, types, workdir / "adjacency.png",
            title=f"knowledge graph: {stats['edges']} edges (count >= {cfg.threshold}); row = subject, column = object",
            annotate=False, cmap="Greys", vmin=0, vmax=1, colorbar_label="edge")


def _write_graphml(path: Path, adjacency, weighted, counts: Counts, types, symmetric: bool) -> None:
    import networkx as nx

    g = nx.Graph() if symmetric else nx.DiGraph()
    for i, t in enumerate(types):
        g.add_node(t, index=i)
    by_pair: dict[tuple[int, int], list[tuple[int, str]]] = {}
    for (si, pid, oi), n in counts.triples.items():
        by_pair.setdefault((si, oi), []).append((n, counts.predicates[pid]))
    for i, j in zip(*np.nonzero(adjacency)):
        if symmetric and j < i:
            continue
        preds = sorted(by_pair.get((int(i), int(j)), []) + (by_pair.get((int(j), int(i)), []) if symmetric and i != j else []),
                       key=lambda x: (-x[0], x[1]))
        top = ";".join(f"{p}:{n}" for n, p in preds[:5])
        g.add_edge(types[i], types[j], weight=int(weighted[i, j]), predicates=top)
    nx.write_graphml(g, path)
