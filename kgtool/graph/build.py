"""The ``build-graph`` stage: Visual Genome relationships -> a pruned knowledge graph over the vocabulary.

Pipeline: resolve the inputs (explicit paths, else ``./data/vg/``, else the bundled demo corpus) -> load and
check the small inputs (vocabulary, alias files, overrides, reference) -> begin the artifact build (reuse an
identical version) -> stream the relationships once, counting (subject type, canonical predicate, object
type) -> write every output inside the build folder, which becomes ``graph/<name>/vN`` in one rename.

Call :func:`build_graph` from Python; ``kgtool build-graph`` is a thin wrapper over it. The jobs live in
their own modules: ``config`` (GraphConfig), ``inputs`` (which files), ``counting`` (the streaming pass),
``outputs`` (matrices and files).
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from kgtool.artifacts import ArtifactStore, Build
from kgtool.console import ProgressDisplay
from kgtool.errors import KgtoolError
from kgtool.figures import BackgroundHeatmap
from kgtool.graph.aliases import AliasTable, load_aliases
from kgtool.graph.compare import compare_adjacency, load_reference
from kgtool.graph.config import GraphConfig
from kgtool.graph.counting import PredicateCanon, count_objects, count_relationships
from kgtool.graph.imported import import_adjacency
from kgtool.graph.inputs import ResolvedInputs, check_file, resolve_inputs
from kgtool.graph.names import NameMapper, Overrides, load_overrides
from kgtool.graph.outputs import assemble, heatmap_style, write_outputs
from kgtool.graph.result import GraphResult
from kgtool.graph.words import normalise
from kgtool.jsonio import load_json
from kgtool.vocab import Vocabulary, load_vocabulary

__all__ = ["GraphConfig", "GraphResult", "build_graph"]

STAGE = "graph"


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
    if cfg.adjacency is not None:  # a released adjacency as it is: no VG counting
        return import_adjacency(cfg, store, force=force)
    if cfg.from_scenes is not None:  # a scene set's own layouts
        from kgtool.graph.from_scenes import graph_from_scenes  # lazy: the scene store, only for this source

        return graph_from_scenes(cfg, store, force=force)
    loaded = _load_small_inputs(cfg)
    inputs = loaded.inputs
    params = _params(cfg, loaded)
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
        stats = load_json(build.existing.file("stats.json"))
        return GraphResult(build.existing, True, stats, inputs, stats.get("reference"))
    build.params = params  # the manifest shows the full config; the fingerprint stays as computed
    return _count_and_write(cfg, loaded, build, progress)


@dataclass
class _SmallInputs:
    """The resolved input paths and the small inputs loaded and checked before any counting."""

    inputs: ResolvedInputs
    vocab: Vocabulary
    obj_aliases: AliasTable
    pred_aliases: AliasTable
    overrides: Overrides
    reference: np.ndarray | None
    canon: PredicateCanon
    predicate_filter: frozenset[str] | None


def _load_small_inputs(cfg: GraphConfig) -> _SmallInputs:
    """Resolve the input paths and load the vocabulary, aliases, overrides and reference, checking each (in this
    order, so that the first bad input is the one reported)."""
    inputs = resolve_inputs(cfg)
    assert inputs.relationships is not None  # resolve_inputs always gives one (at least the demo corpus)
    check_file(inputs.relationships, "relationships file")
    check_file(inputs.objects, "objects file")
    check_file(inputs.object_aliases, "object alias file")
    check_file(inputs.predicate_aliases, "predicate alias file")
    vocab = load_vocabulary(cfg.vocab)
    obj_aliases = load_aliases(inputs.object_aliases)
    pred_aliases = load_aliases(inputs.predicate_aliases)
    overrides = load_overrides(cfg.mapping_overrides, vocab.types)
    reference = load_reference(cfg.reference, vocab.types) if cfg.reference is not None else None
    canon = PredicateCanon(pred_aliases)
    predicate_filter = frozenset(canon(p) for p in cfg.predicates if normalise(p)) if cfg.predicates else None
    if cfg.predicates and not predicate_filter:
        raise KgtoolError("--predicates: no predicate given")
    return _SmallInputs(inputs, vocab, obj_aliases, pred_aliases, overrides, reference, canon, predicate_filter)


def _params(cfg: GraphConfig, loaded: _SmallInputs) -> dict:
    """The version's parameters; all but ``config`` make its fingerprint."""
    vocab, predicate_filter = loaded.vocab, loaded.predicate_filter
    return {
        "threshold": cfg.threshold,
        "symmetric": cfg.symmetric,
        "self_loops": cfg.self_loops,
        "fuzzy": cfg.fuzzy,
        "head_nouns": cfg.head_nouns,
        "predicates": sorted(predicate_filter) if predicate_filter else None,
        "vocabulary": vocab.source,
        "vocabulary_types": len(vocab),
        "vocabulary_sha256": _sha_text("\n".join(vocab.types)),
        "source": loaded.inputs.source,
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()},
    }


def _count_and_write(cfg: GraphConfig, loaded: _SmallInputs, build: Build, progress: bool) -> GraphResult:
    """The streaming count of the relationships (and objects), then every output written into the build."""
    inputs, vocab = loaded.inputs, loaded.vocab
    assert inputs.relationships is not None
    mapper = NameMapper(vocab.types, loaded.obj_aliases, loaded.overrides, fuzzy=cfg.fuzzy,
                        head_nouns=cfg.head_nouns)
    # the heatmap's process imports matplotlib and lays out the figure on another core while VG is counted
    with BackgroundHeatmap((len(vocab), len(vocab)), vocab.types, vocab.types, **heatmap_style()) as painter:
        with ProgressDisplay(progress) as bar:
            task = bar.bytes_task(f"reading {inputs.relationships.name}")
            counts = count_relationships(inputs.relationships, mapper, loaded.canon, loaded.predicate_filter,
                                         on_progress=task)
            if inputs.objects is not None:
                task = bar.bytes_task(f"reading {inputs.objects.name}")
                counts.object_occurrences, _ = count_objects(inputs.objects, on_progress=task)

        result = assemble(counts, vocab, mapper, cfg)
        reference = loaded.reference
        comparison = compare_adjacency(result["adjacency"], reference, vocab.types) if reference is not None else None
        stats = result["stats"]
        stats["inputs"] = _input_stats(cfg, loaded)
        if comparison is not None:
            stats["reference"] = {"path": str(cfg.reference), **{k: v for k, v in comparison.items()
                                                                 if k != "rows_differing_most"}}
        with build as workdir:
            write_outputs(workdir, result, vocab, cfg, comparison, painter)
            build.extra["stats"] = {k: stats[k] for k in ("nodes", "edges", "self_loops", "relationships")}
            if inputs.is_demo:
                build.extra["demo"] = "built from kgtool's bundled synthetic demo corpus, not from Visual Genome"
    assert build.artifact is not None
    return GraphResult(build.artifact, False, stats, inputs, comparison)


def _input_stats(cfg: GraphConfig, loaded: _SmallInputs) -> dict:
    """stats.json's ``inputs``: which files were read, and the alias groups they held."""
    inputs = loaded.inputs
    return {
        "source": inputs.source,
        "relationships": str(inputs.relationships),
        "objects": str(inputs.objects) if inputs.objects else None,
        "object_aliases": str(inputs.object_aliases) if inputs.object_aliases else None,
        "object_alias_groups": len(loaded.obj_aliases),
        "predicate_aliases": str(inputs.predicate_aliases) if inputs.predicate_aliases else None,
        "predicate_alias_groups": len(loaded.pred_aliases),
        "mapping_overrides": str(cfg.mapping_overrides) if cfg.mapping_overrides else None,
        "demo": inputs.is_demo,
    }


def _sha_text(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()
