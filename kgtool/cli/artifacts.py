"""`kgtool artifacts list|show|verify|gc`: what exists in the store, where it came from, whether it is intact."""

from __future__ import annotations

import json
from typing import Annotated, Optional

import typer

from kgtool.artifacts import ArtifactStore
from kgtool.cli.common import DEFAULT_OUT, OutOption, echo, handle_errors
from kgtool.errors import KgtoolError

artifacts_app = typer.Typer(help="List, describe and verify artifact versions; remove what crashed builds left.",
                            no_args_is_help=True)


@artifacts_app.command("list")
@handle_errors
def list_artifacts(
    stage: Annotated[Optional[str], typer.Argument(help="Only this stage.")] = None,
    out: OutOption = DEFAULT_OUT,
) -> None:
    """List every artifact version: stage/name/vN, creation time, number of files."""
    store = ArtifactStore(out)
    found = store.list(stage)
    if not found:
        echo(f"no artifacts under {out}")
        return
    for a in found:
        m = a.manifest
        echo(f"{a.ref:40s} {m.get('created', '?'):26s} {len(m.get('outputs', {})):3d} files  {a.path}")


@artifacts_app.command("show")
@handle_errors
def show_artifact(
    ref: Annotated[str, typer.Argument(help="stage, stage/name, stage/name/vN, or a version folder.")],
    out: OutOption = DEFAULT_OUT,
    as_json: Annotated[bool, typer.Option("--json", help="Print the whole manifest as JSON.")] = False,
) -> None:
    """Describe one version: parameters, inputs, upstream artifacts and outputs."""
    store = ArtifactStore(out)
    parts = [p for p in ref.strip("/").split("/") if p]
    if not parts:
        raise KgtoolError("empty artifact reference")
    from pathlib import Path  # lazy: CLI start-up

    if (Path(ref) / "manifest.json").is_file():
        from kgtool.artifacts import read_manifest  # lazy: CLI start-up

        stage = read_manifest(Path(ref))["stage"]
        artifact = store.resolve(ref, stage)
    else:
        stage, rest = parts[0], "/".join(parts[1:]) or None
        artifact = store.resolve(rest, stage)
    m = artifact.manifest
    if as_json:
        echo(json.dumps(m, indent=2))
        return
    echo(f"{artifact.ref}  ({artifact.path})")
    echo(f"  created     {m.get('created')}  kgtool {m.get('kgtool_version')}  commit {m.get('git_commit')}")
    echo(f"  fingerprint {m.get('fingerprint')}")
    echo("  parameters:")
    for k, v in (m.get("params") or {}).items():
        echo(f"    {k} = {json.dumps(v, default=str)}")
    if m.get("inputs"):
        echo("  inputs:")
        for role, rec in m["inputs"].items():
            echo(f"    {role}: {rec['path']}  ({rec['size']} bytes, sha256 {rec['sha256'][:12]}…)")
    if m.get("upstream"):
        echo("  upstream:")
        for u in m["upstream"]:
            echo(f"    {u['stage']}/{u['name']}/v{u['version']}  {u['path']}")
    echo("  outputs:")
    for rel, rec in (m.get("outputs") or {}).items():
        echo(f"    {rel:32s} {rec['size']:>12d} bytes  sha256 {rec['sha256'][:12]}…")
    skip = {"stage", "name", "version", "created", "kgtool_version", "git_commit", "fingerprint", "params",
            "inputs", "upstream", "outputs"}
    for key in m:
        if key not in skip:
            echo(f"  {key}: {json.dumps(m[key], default=str)[:2000]}")


@artifacts_app.command("verify")
@handle_errors
def verify_artifacts(
    ref: Annotated[Optional[str], typer.Argument(help="One version (stage, stage/name, stage/name/vN or a version "
                                                      "folder, as show takes it); default: every version.")] = None,
    out: OutOption = DEFAULT_OUT,
) -> None:
    """Re-hash every output against its manifest; report missing, changed and unexpected files, the build
    folders crashed builds left and unfinished runs. Exit 1 on any mismatch."""
    from kgtool.verify import verify_store  # lazy: CLI start-up

    store = ArtifactStore(out)
    report = verify_store(store, ref)
    bad = {f.ref for f in report.findings}
    for r, n in report.checked:
        if r not in bad:
            echo(f"ok          {r}  ({n} files)")
    for f in report.findings:
        echo(f"{f.kind.upper():11s} {f.ref}" + (f"  {f.file}" if f.file else "")
             + (f"  ({f.detail})" if f.detail else ""))
    for b in report.builds:
        label = {"stale": "stale build", "live": "building", "unknown": "build?"}[b.state]
        hint = "; kgtool artifacts gc removes it" if b.state == "stale" else ""
        echo(f"{label:11s} {b.path}  ({b.reason}{hint})")
    for folder, status in report.unfinished:
        echo(f"unfinished  {folder}  (training run, status {status}; kgtool train --resume {folder.parent.name})")
    stale = sum(b.state == "stale" for b in report.builds)
    checked = {r for r, _ in report.checked}
    not_versions = len(bad - checked)  # vN folders without a manifest
    echo(f"{len(checked)} versions checked, {len(bad & checked)} with mismatches"
         + (f"; {not_versions} version folder{'s' if not_versions != 1 else ''} without a manifest"
            if not_versions else "")
         + (f"; {stale} stale build folder{'s' if stale != 1 else ''}" if stale else ""))
    if not report.ok:
        raise typer.Exit(1)


@artifacts_app.command("gc")
@handle_errors
def gc_artifacts(
    out: OutOption = DEFAULT_OUT,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Only say what would be removed.")] = False,
) -> None:
    """Remove the hidden build folders of builds whose process is gone (never a version, never a folder that
    a live process is writing)."""
    from kgtool.verify import collect_garbage  # lazy: CLI start-up

    res = collect_garbage(ArtifactStore(out), dry_run=dry_run)
    verb = "would remove" if dry_run else "removed"
    for b, size in res.removed:
        echo(f"{verb} {b.path}  ({size / 1e6:.1f} MB; {b.reason})")
    for b in res.kept:
        echo(f"kept {b.path}  ({b.reason})")
    total = sum(size for _, size in res.removed)
    echo(f"{verb} {len(res.removed)} stale build folder{'s' if len(res.removed) != 1 else ''} ({total / 1e6:.1f} MB)")


def register(app: typer.Typer) -> None:
    """Add the `artifacts` group to the main app."""
    app.add_typer(artifacts_app, name="artifacts")
