"""CLI commands of the graph stage: ``kgtool build-graph`` (registered by `register`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Optional

import typer

from kgtool.cli.common import DEFAULT_OUT, ChoicesHelp, ForceOption, OutOption, echo, echo_reused, handle_errors
from kgtool.graph.config import GraphConfig
from kgtool.vocab import parse_name_list

if TYPE_CHECKING:  # annotations only: the command imports its stage when it runs (CLI start-up)
    from kgtool.graph.result import GraphResult

# paths are checked by the stage, not by click: a bad path is one clear line, not a usage dump


@handle_errors
def build_graph_cmd(
    relationships: Annotated[Optional[Path], typer.Option(
        "--relationships", help="VG relationships.json / .json.gz / .json.zip (default: data/vg/, else the"
        " bundled demo corpus).")] = None,
    objects: Annotated[Optional[Path], typer.Option(
        "--objects", help="Optional VG objects.json[.gz|.zip]: object counts per name in mapping.csv.")] = None,
    object_aliases: Annotated[Optional[Path], typer.Option(
        "--object-aliases", help="VG object_alias.txt (default: data/vg/object_alias.txt).")] = None,
    predicate_aliases: Annotated[Optional[Path], typer.Option(
        "--predicate-aliases", help="VG relationship_alias.txt / predicate_alias.txt (default: in data/vg/).")] = None,
    vocab: Annotated[Optional[Path], typer.Option(
        "--vocab", help="Vocabulary file (.txt one type a line, or .json list); default MJOLNIR's 101 types.")] = None,
    mapping_overrides: Annotated[Optional[Path], typer.Option(
        "--mapping-overrides", help="Force/forbid name matches: 'Type = name, ...' / 'Type != name, ...'.")] = None,
    predicates: Annotated[Optional[str], typer.Option(
        "--predicates", help="Only count these canonical predicates, comma-separated (e.g. 'on,near').")] = None,
    threshold: Annotated[int, typer.Option(
        "--threshold",
        help="Edge where the count summed over predicates is >= this (MJOLNIR: 5).")] = GraphConfig.threshold,
    symmetric: Annotated[bool, typer.Option(
        "--symmetric", help="Add a->b and b->a counts before thresholding (undirected graph).")] = False,
    no_self_loops: Annotated[bool, typer.Option("--no-self-loops", help="Zero the diagonal.")] = False,
    fuzzy: Annotated[bool, typer.Option(
        "--fuzzy", help="Also match close spellings (difflib ratio >= 0.88) of names nothing else matched.")] = False,
    head_nouns: Annotated[bool, typer.Option(
        "--head-nouns", help="Also match multi-word names by their trailing words ('coffee mug' -> Mug).")] = False,
    reference: Annotated[Optional[Path], typer.Option(
        "--reference", help="Compare with a reference adjacency (.npy / .csv, same node order).")] = None,
    adjacency: Annotated[Optional[Path], typer.Option(
        "--adjacency", help="Use a released adjacency (.npy / .csv, the vocabulary's node order; e.g. MJOLNIR's "
        "adjmat.npy) as the graph instead of counting VG relationships.")] = None,
    adjacency_weighted: Annotated[Optional[Path], typer.Option(
        "--adjacency-weighted", help="With --adjacency: its relationship counts (e.g. MJOLNIR's adjmat_w.npy), "
        "for mjolnir-o-w (default: the binary adjacency).")] = None,
    from_scenes: Annotated[Optional[str], typer.Option(
        "--from-scenes", help="Build the graph from a scene set's own layouts (e.g. builtin, alfred): an edge "
        "joins two types within --radius metres of each other or on one receptacle in at least --threshold "
        "floorplans of --split.")] = None,
    split: Annotated[str, typer.Option(
        "--split", help="With --from-scenes: the floorplans counted: train (default), rl-train, val, test or "
        "all.")] = GraphConfig.scene_split,
    radius: Annotated[float, typer.Option(
        "--radius",
        help="With --from-scenes: the distance in metres within which two objects are near.")] = GraphConfig.radius,
    data_dir: Annotated[Path, typer.Option(
        "--data-dir", help="Where default inputs are looked for.")] = GraphConfig.data_dir,
    name: Annotated[str, typer.Option("--name", help="Artifact name (graph/<name>/vN).")] = GraphConfig.name,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Visual Genome relationships -> knowledge graph over the vocabulary types (adjacency, edges, mapping)."""
    import sys  # lazy: CLI start-up

    from kgtool.artifacts import ArtifactStore  # lazy: CLI start-up
    from kgtool.graph.build import build_graph  # lazy: CLI start-up

    preds = parse_name_list(predicates) or ()
    if predicates is not None and not preds:
        from kgtool.errors import KgtoolError  # lazy: CLI start-up

        raise KgtoolError("--predicates: give at least one predicate, e.g. --predicates on,near")
    cfg = GraphConfig(
        relationships=relationships, objects=objects, object_aliases=object_aliases,
        predicate_aliases=predicate_aliases, vocab=vocab, mapping_overrides=mapping_overrides,
        predicates=preds, threshold=threshold, symmetric=symmetric, self_loops=not no_self_loops,
        fuzzy=fuzzy, head_nouns=head_nouns, reference=reference, name=name, data_dir=data_dir,
        adjacency=adjacency, adjacency_weighted=adjacency_weighted, from_scenes=from_scenes, scene_split=split,
        radius=radius,
    )
    result = build_graph(
        cfg, ArtifactStore(out), force=force, progress=not quiet and sys.stderr.isatty(),
    )
    _echo_result(cfg, result)


def _echo_result(cfg: GraphConfig, result: GraphResult) -> None:
    """What build-graph built: its notes, where the graph came from, its size, and the reference comparison."""
    for note in result.inputs.notes:
        typer.echo(f"note: {note}", err=True)
    a, s = result.artifact, result.stats
    if result.reused:
        echo_reused(a.ref)
    else:
        echo(f"built {a.ref}")
    _echo_source(cfg, result)
    unmatched = s.get("unmatched_types") or []
    if unmatched:
        shown = ", ".join(unmatched[:12]) + (" ..." if len(unmatched) > 12 else "")
        echo(f"  unmatched     {len(unmatched)} types matched no VG name: {shown} (unmatched_types.txt)")
    if result.reference:
        _echo_reference(result.reference)
    echo(f"  files         {a.path}")


def _echo_source(cfg: GraphConfig, result: GraphResult) -> None:
    """The source and graph lines, one pair per kind of source (scenes, a released adjacency, VG)."""
    s = result.stats
    if cfg.from_scenes is not None:
        inp = s["inputs"]
        echo(f"  source        scenes {inp['scenes']}: {inp['floorplans']} floorplans ({inp['split']}), related "
             f"within {inp['radius']:g} m or on one receptacle")
        echo(f"  graph         {s['nodes']} nodes, {s['edges']} edges (in >= {inp['threshold']} floorplans), "
             f"{s['self_loops']} self-loops, {s['isolated_nodes']} isolated")
    elif cfg.adjacency is not None:
        echo(f"  source        {cfg.adjacency} (imported as it is)")
        echo(f"  graph         {s['nodes']} nodes, {s['edges']} edges, {s['self_loops']} self-loops, "
             f"{s['isolated_nodes']} isolated")
    else:
        rel = s["relationships"]
        source = "DEMO corpus" if result.inputs.is_demo else str(result.inputs.relationships)
        echo(f"  source        {source}")
        echo(f"  relationships {rel['read']} read, {rel['matched']} matched, "
             + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in rel["skipped"].items() if v))
        echo(f"  graph         {s['nodes']} nodes, {s['edges']} edges (count >= {s['threshold']}), "
             f"{s['self_loops']} self-loops, {s['isolated_nodes']} isolated")


def _echo_reference(ref: dict) -> None:
    """The comparison with --reference: agreement, then the rows that differ most."""
    echo(f"  reference     precision {ref['precision']:.3f}, recall {ref['recall']:.3f}, "
         f"Jaccard {ref['jaccard']:.3f} ({ref['common_edges']} common of {ref['built_edges']} built /"
         f" {ref['reference_edges']} reference edges)")
    for row in (ref.get("rows_differing_most") or [])[:5]:
        echo(f"    {row['type']:16s} {row['differing']:3d} differ  (+{len(row['only_built'])} only built,"
             f" -{len(row['only_reference'])} only reference)")


def register(app: typer.Typer) -> None:
    """Add this stage's commands to the main app."""
    app.command("build-graph", cls=ChoicesHelp)(build_graph_cmd)
