"""`kgtool artifacts list|show`: what exists in the store and where it came from."""

from __future__ import annotations

import json
from typing import Annotated, Optional

import typer

from kgtool.artifacts import ArtifactStore
from kgtool.cli.common import DEFAULT_OUT, OutOption, echo, handle_errors
from kgtool.errors import KgtoolError

artifacts_app = typer.Typer(help="List and describe artifact versions.", no_args_is_help=True)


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
    from pathlib import Path

    if (Path(ref) / "manifest.json").is_file():
        from kgtool.artifacts import read_manifest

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
