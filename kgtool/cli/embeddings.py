"""CLI commands of the embeddings stage: ``kgtool export-glove`` (registered by `register`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from kgtool.cli.common import DEFAULT_OUT, ChoicesHelp, ForceOption, OutOption, echo, echo_reused, handle_errors
from kgtool.embeddings.config import ExportConfig
from kgtool.vocab import parse_name_list

# paths are checked by the stage, not by click: a bad path is one clear line naming the file; the defaults are
# ExportConfig's (the one place they are set)


@handle_errors
def export_glove_cmd(
    glove: Annotated[Optional[Path], typer.Option(
        "--glove", help="GloVe text file: .txt, .txt.gz, or the .zip as distributed (e.g. glove.840B.300d.zip)."
        " Default: the embedded offline source (packaged glove.6B 50-d vectors).")] = ExportConfig.glove,
    vocab: Annotated[Optional[Path], typer.Option(
        "--vocab", help="Vocabulary file (.txt one type a line, or .json list); default MJOLNIR's "
                        "101 types.")] = ExportConfig.vocab,
    words: Annotated[Optional[str], typer.Option(
        "--words", help="Extra types appended to the vocabulary, comma-separated (e.g. 'TVStand,Bottle').")] = None,
    aliases: Annotated[Optional[Path], typer.Option(
        "--aliases",
        help="Overrides, one 'Type -> word word...' per line (e.g. 'TableTop -> table top').")] = ExportConfig.aliases,
    dim: Annotated[Optional[int], typer.Option(
        "--dim", help="Expected number of values per line; default: detected from the file.")] = ExportConfig.dim,
    member: Annotated[Optional[str], typer.Option(
        "--member",
        help="The text member to read from a .zip holding several (e.g. glove.6B.300d.txt).")] = ExportConfig.member,
    allow_missing: Annotated[bool, typer.Option(
        "--allow-missing", help="Zero vector (rule 'missing') for types with no vector, "
                                "instead of an error.")] = ExportConfig.allow_missing,
    name: Annotated[Optional[str], typer.Option(
        "--name", help="Artifact name (embeddings/<name>/vN); default 'glove' with --glove, "
                       "else 'offline'.")] = ExportConfig.name,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Word-vector table of the vocabulary: embeddings.npy, vocab.txt, CSV, SAVN/MJOLNIR HDF5, cosine heatmap."""
    import sys  # lazy: CLI start-up

    from kgtool.artifacts import ArtifactStore  # lazy: CLI start-up
    from kgtool.embeddings.export import export_embeddings  # lazy: CLI start-up

    extra = parse_name_list(words) or ()
    cfg = ExportConfig(glove=glove, vocab=vocab, words=extra, aliases=aliases, dim=dim, member=member,
                       allow_missing=allow_missing, name=name)
    result = export_embeddings(
        cfg, ArtifactStore(out), force=force, progress=not quiet and sys.stderr.isatty(),
        log=lambda m: typer.echo(f"note: {m}", err=True),
    )
    a = result.artifact
    if result.reused:
        echo_reused(a.ref)
    else:
        echo(f"built {a.ref}")
    src = result.source
    what = src.get("path") or f"{src.get('package')} {src.get('package_version', '')}".strip()
    echo(f"  source: {src.get('kind')} {what}")
    rules = ", ".join(f"{r} {c}" for r, c in sorted(result.rule_counts.items(), key=lambda x: -x[1]))
    echo(f"  {len(result.types)} types x {result.dim} dims; rules: {rules}")
    s = result.stats
    if s.get("lines_read") is not None:
        echo(f"  {s['lines_read']:,} lines read, {s.get('malformed_lines', 0):,} malformed skipped, "
             f"{s.get('duplicates', 0):,} duplicate tokens (first kept)")
    if result.missing:
        echo(f"  missing (zero vectors): {', '.join(result.missing)}")
    echo(f"  {a.path}/embeddings.npy  (also vocab.txt, embeddings.csv, embeddings.hdf5, cosine.npy, cosine.png)")


def register(app: typer.Typer) -> None:
    """Add this stage's commands to the main app."""
    app.command("export-glove", cls=ChoicesHelp)(export_glove_cmd)
