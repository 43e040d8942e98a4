"""The files of a run folder while it trains (``runs/<name>/.inprogress``): names, JSON state, CSV logs."""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.jsonio import load_json

STAGE = "runs"
INPROGRESS = ".inprogress"
EPISODE_FIELDS = ["episode", "worker", "room", "floorplan", "target", "start", "success", "length",
                  "optimal_length", "spl", "reward", "frames", "wall_s"]
GRAPH_ACTIVE_FIELDS = ["graph_active", "active_gcn1", "active_gcn2", "active_gcn3", "active_context"]
VAL_FIELDS = ["episode", "sr", "spl", "length", "reward", "episodes", "checkpoint", "best", "frames", "wall_s",
              "cpu_s", "train_sr", "train_episodes", *GRAPH_ACTIVE_FIELDS]
"""validation.csv's columns; ``train_sr`` / ``train_episodes`` (the SR on training floorplans and its episode
count, ``--train-sr-episodes``) are empty when the run does not measure it, absent in runs from before it.
``graph_active`` is the smallest active fraction (0-1) of the model's graph stages over the validation
states, ``active_<stage>`` each stage's (kgtool.agents.graph_activity); empty for a model without them."""


def train_sr_columns(val: dict[str, Any]) -> dict[str, str]:
    """validation.csv's ``train_sr`` and ``train_episodes`` of one validation (empty when it had no
    training-floorplan list)."""
    tr = val.get("train_floorplans")
    if not tr:
        return {"train_sr": "", "train_episodes": ""}
    return {"train_sr": f"{tr['sr']:.4f}", "train_episodes": str(int(tr["episodes"]))}


def graph_active_columns(val: dict[str, Any]) -> dict[str, str]:
    """validation.csv's graph-activity columns of one validation (empty for a model without graph stages)."""
    fractions = val.get("graph_activity") or {}
    row = {name: "" for name in GRAPH_ACTIVE_FIELDS}
    if fractions:
        row["graph_active"] = f"{min(fractions.values()):.4f}"
        for stage, frac in fractions.items():
            if f"active_{stage}" in row:
                row[f"active_{stage}"] = f"{frac:.4f}"
    return row


def _pid_alive(pid: int) -> bool:
    if pid <= 0 or pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def read_run_json(path: Path) -> dict[str, Any]:
    try:
        return load_json(path)
    except (OSError, json.JSONDecodeError) as exc:
        raise KgtoolError(f"{path}: unreadable run state ({exc})") from None


def write_run_json(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def truncate_csv(path: Path, fields: list[str], max_episode: int) -> None:
    """Keep the header and the rows whose episode is <= max_episode."""
    if not path.is_file():
        return
    with open(path, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("episode", "").isdigit() and int(r["episode"]) <= max_episode]
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def upstream_refs(upstream: list[dict[str, Any]]) -> dict[str, Any]:
    """The refs (``name/vN``) of a run's recorded upstream artifacts by stage; the ``m`` stage's by room name."""
    refs: dict[str, Any] = {"m": {}}
    for u in upstream:
        ref = f"{u['name']}/v{u['version']}"
        if u["stage"] == "m":
            refs["m"][u["name"]] = ref
        else:
            refs[u["stage"]] = ref
    return refs


def session_seeds(seed: int, session: int, workers: int) -> list[int]:
    ss = np.random.SeedSequence([int(seed), int(session)])
    return [int(s) for s in ss.generate_state(workers, dtype=np.uint32)]


def inprogress_dir(store: ArtifactStore, name: str) -> Path:
    """The folder of run ``name`` while it trains, ``<out>/runs/<name>/.inprogress``."""
    return store.root / STAGE / name / INPROGRESS


def check_not_running(run_dir: Path) -> dict[str, Any]:
    """The run's state; refuses a run that an older kgtool (no writer lock) is training right now. Called by the
    holder of the run's writer lock (kgtool.train.writer), so a run with a ``writer`` record has no other writer."""
    state_path = run_dir / "state.json"
    state = read_run_json(state_path) if state_path.is_file() else {}
    if not isinstance(state, dict):
        raise KgtoolError(f"{state_path}: unreadable run state (not a JSON object)")
    if state.get("writer"):
        return state
    pid = int(state.get("pid") or 0)
    if state.get("status") == "running" and _pid_alive(pid):
        raise KgtoolError(f"{run_dir}: this run is being trained right now (pid {pid})")
    return state


def link_or_copy_run(src: Path, dst: Path, checkpoint_dir: str) -> None:
    """Put an unfinished run's files into its version's build folder, leaving ``src`` whole until the version
    exists (a kill before then leaves a run that ``--resume`` continues). Checkpoints are hard links: each is
    written once and never changed. Everything else is copied, since a resumed run appends to its logs."""
    for path in sorted(src.rglob("*")):
        rel = path.relative_to(src)
        target = dst / rel
        if path.is_dir():
            target.mkdir(parents=True, exist_ok=True)
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        if rel.parts[0] == checkpoint_dir:
            try:
                os.link(path, target)
                continue
            except OSError:  # a file system without hard links
                pass
        shutil.copy2(path, target)
