"""Checkpoints of a training run, and loading a trained agent for evaluation.

A checkpoint ``checkpoint-ep000123456.pt`` (episodes trained, zero-padded) is one ``torch.save`` dict:
``format``, ``model_name``, ``model_state``, ``optimizer_state``, ``episodes``, ``frames``, ``config``,
``model_inputs`` (the raw adjacency, weighted adjacency, word vectors and types the model was built from, so
a checkpoint is self-contained), ``observation`` (the observation builder's types, word vectors and box rule) and
``validation`` (the validation result of this checkpoint when it was validated). It is written to a
temporary file and moved into place with ``os.replace``, so a kill never leaves a half-written checkpoint.

Loading never runs code from the file: ``torch.load(weights_only=True)`` with an allow-list of exactly the
numpy pieces a kgtool checkpoint holds (:data:`SAFE_NUMPY_GLOBALS`); anything else in the pickle (a function
call, a class of another package) is refused with one line before any of it is executed.
"""

from __future__ import annotations

import os
import pickle
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.jsonio import load_json

try:
    from numpy._core import multiarray  # numpy >= 2
except ImportError:  # numpy 1.26, which pyproject allows
    from numpy.core import multiarray  # type: ignore[no-redef]  # the same module, where numpy 1.x has it

FORMAT = "kgtool-a3c-checkpoint/1"
CHECKPOINT_DIR = "checkpoints"
_NAME = re.compile(r"^checkpoint-ep(\d{9,})\.pt$")


def checkpoint_name(episodes: int) -> str:
    return f"checkpoint-ep{episodes:09d}.pt"


def list_checkpoints(folder: Path) -> list[tuple[int, Path]]:
    """(episodes, path) of every checkpoint in ``folder``, oldest first."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = []
    for p in folder.iterdir():
        m = _NAME.match(p.name)
        if m and p.is_file():
            found.append((int(m.group(1)), p))
    return sorted(found)


def save_checkpoint(folder: Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` as ``checkpoint-ep<episodes>.pt`` atomically; returns its path."""
    import torch  # lazy: torch

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / checkpoint_name(int(payload["episodes"]))
    tmp = folder / f".{path.name}.{os.getpid()}.tmp"
    try:
        torch.save({"format": FORMAT, **payload}, tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:  # a full disk or a kill signal: no half-written temporary left beside the checkpoints
        tmp.unlink(missing_ok=True)
        raise
    return path


def safe_globals() -> list:
    """The numpy globals a kgtool checkpoint needs beyond torch's own weights-only set (arrays and scalars).

    Each only rebuilds an array or a scalar from bytes; the object dtype is not among them, so no pickled Python
    object can hide inside an array. ``numpy.core`` is the module name numpy 1.x wrote.
    """
    found: list = [np.ndarray, np.dtype, multiarray._reconstruct, multiarray.scalar,
                   (multiarray._reconstruct, "numpy.core.multiarray._reconstruct"),
                   (multiarray.scalar, "numpy.core.multiarray.scalar")]
    for name in ("Float16DType", "Float32DType", "Float64DType", "Int8DType", "Int16DType", "Int32DType",
                 "Int64DType", "UInt8DType", "UInt16DType", "UInt32DType", "UInt64DType", "BoolDType", "StrDType",
                 "BytesDType"):
        found.append(getattr(np.dtypes, name))
    return found


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint; one clear error when it is missing, truncated, not a kgtool checkpoint or unsafe.

    Unsafe: the pickle names any global outside torch's weights-only set and :func:`safe_globals` (for
    instance a function to call); nothing of it runs.
    """
    import torch  # lazy: torch

    path = Path(path)
    if not path.is_file():
        raise KgtoolError(f"{path}: checkpoint not found")
    try:
        with torch.serialization.safe_globals(safe_globals()), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch's pickle-protocol notice on foreign files: not the user's concern
            data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        text = str(exc)
        if any(k in text.lower() for k in ("weights only load failed", "unsupported global", "unsupported operand")):
            raise KgtoolError(_refusal(path, text)) from None
        raise KgtoolError(f"{path}: corrupt checkpoint (UnpicklingError: {text.splitlines()[0][:120]})") from None
    except Exception as exc:  # a damaged file makes torch's zip and weights-only readers raise
        # RuntimeError, EOFError, BadZipFile, struct.error, ValueError, ...; nothing of the file has run
        first = (str(exc).splitlines() or [""])[0][:120]
        raise KgtoolError(f"{path}: corrupt checkpoint ({type(exc).__name__}: {first})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise KgtoolError(f"{path}: not a kgtool training checkpoint")
    for key in ("model_name", "model_state", "episodes", "model_inputs"):
        if key not in data:
            raise KgtoolError(f"{path}: corrupt checkpoint (no {key})")
    return data


def _refusal(path: Path, message: str) -> str:
    """The one line for a pickle that torch's weights-only unpickler refused (names the global it met)."""
    m = re.search(r"unsupported (?:global: )?GLOBAL ([\w.]+)", message, re.IGNORECASE)
    if m:
        return (f"{path}: refused: the checkpoint calls or builds {m.group(1)}, which a kgtool checkpoint never "
                "does; nothing of it was run")
    m = re.search(r"unsupported operand (\d+)", message, re.IGNORECASE)
    detail = f"pickle operand {m.group(1)}" if m else "objects outside the allow-list"
    return (f"{path}: corrupt checkpoint (not a torch checkpoint kgtool can read safely: {detail}; "
            "nothing of it was run)")


def prune_checkpoints(folder: Path, keep_last: int, protect: set[Path] | None = None) -> None:
    """Delete all but the newest ``keep_last`` checkpoints, never one in ``protect`` (the best)."""
    protect = {Path(p).resolve() for p in (protect or set())}
    found = list_checkpoints(folder)
    for _, p in found[: max(0, len(found) - keep_last)]:
        if p.resolve() not in protect:
            p.unlink(missing_ok=True)


# ----------------------------------------------------------------------------------------------- loading
@dataclass
class TrainedAgent:
    """A trained model, ready for evaluation (see docs/interfaces.md)."""

    model: Any  # nn.Module in eval mode
    model_name: str
    config: dict[str, Any]
    run: Artifact | None
    checkpoint_path: Path
    episodes_trained: int
    types: tuple[str, ...]
    upstream: dict[str, Artifact] = field(default_factory=dict)
    observation_builder: Any = None  # kgtool.agents.observation.ObservationBuilder
    validation: dict[str, Any] | None = None


def build_model_from_checkpoint(data: dict[str, Any]):
    """Instantiate the registered model of a checkpoint and load its weights (eval mode)."""
    from kgtool.agents.registry import make_model  # lazy: torch

    inputs = dict(data["model_inputs"])
    model = make_model(data["model_name"], **inputs)
    try:
        model.load_state_dict(data["model_state"])
    except (RuntimeError, KeyError) as exc:
        raise KgtoolError(f"checkpoint weights do not fit model {data['model_name']} ({str(exc).splitlines()[0][:160]})"
                          ) from None
    model.eval()
    return model


def _upstream(store: ArtifactStore, run: Artifact) -> dict[str, Artifact]:
    out: dict[str, Artifact] = {}
    for ident in run.manifest.get("upstream", []):
        stage, name, version = ident.get("stage"), ident.get("name"), ident.get("version")
        try:
            art = store.resolve(f"{stage}/{name}/v{version}", stage)
        except KgtoolError:
            p = Path(ident.get("path", ""))
            if not (p / "manifest.json").is_file():
                continue
            art = Artifact(stage, name, int(version), p)
        key = stage if stage != "m" else f"m/{name}"
        out[key] = art
    m_rooms = {k[2:]: v for k, v in out.items() if k.startswith("m/")}
    if m_rooms:
        out["m"] = m_rooms  # type: ignore[assignment]
    return out


def resolve_checkpoint(run_path: Path, checkpoint: str | Path) -> Path:
    """``best`` (chosen on validation), ``last``, a checkpoint file name, or a path."""
    folder = Path(run_path) / CHECKPOINT_DIR
    if str(checkpoint) == "best":
        best = Path(run_path) / "best.json"
        if best.is_file():
            name = load_json(best)["checkpoint"]
            return folder / name
        checkpoint = "last"
    if str(checkpoint) == "last":
        found = list_checkpoints(folder)
        if not found:
            raise KgtoolError(f"{run_path}: the run has no checkpoints")
        return found[-1][1]
    p = Path(checkpoint)
    if p.is_file():
        return p
    if (folder / str(checkpoint)).is_file():
        return folder / str(checkpoint)
    raise KgtoolError(f"{checkpoint}: no such checkpoint in {folder} (use best, last, a file name or a path)")


def _run_model(run: Artifact) -> str | None:
    path = run.path / "config.json"
    try:
        return load_json(path).get("model") if path.is_file() else None
    except (OSError, ValueError):
        return None


def load_trained_agent(store: ArtifactStore, run_ref: str | Path | None, checkpoint: str | Path = "best"
                       ) -> TrainedAgent:
    """Load a trained run's model (``best`` on validation by default), eval mode, with its observation builder."""
    from kgtool.agents.observation import ObservationBuilder  # lazy: torch

    run = store.resolve(run_ref, "runs")
    path = resolve_checkpoint(run.path, checkpoint)
    data = load_checkpoint(path)
    run_model = _run_model(run)
    if run_model is not None and data.get("model_name") != run_model:
        raise KgtoolError(f"{path}: a checkpoint of model {data.get('model_name')}, not of run {run.ref}'s model "
                          f"{run_model}")
    model = build_model_from_checkpoint(data)
    obs = data.get("observation") or {}
    types = tuple(obs.get("types") or data["model_inputs"].get("types") or ())
    wv = obs.get("word_vectors")
    if wv is None:
        wv = data["model_inputs"].get("word_vectors")
    builder = (ObservationBuilder(types, np.asarray(wv, dtype=np.float32), str(obs.get("box_rule", "largest")))
               if wv is not None else None)
    upstream = _upstream(store, run)
    from kgtool.agents.registry import model_spec  # lazy: torch

    if builder is not None and model_spec(data["model_name"]).needs_features:  # visual models: + ResNet maps
        from kgtool.vision.visual_inputs import visual_builder  # lazy: torch

        builder = visual_builder(store, builder, upstream)
    config_path = run.path / "config.json"
    config = load_json(config_path) if config_path.is_file() else dict(data.get("config") or {})
    return TrainedAgent(
        model=model, model_name=data["model_name"], config=config, run=run, checkpoint_path=path,
        episodes_trained=int(data["episodes"]), types=types, upstream=upstream,
        observation_builder=builder, validation=data.get("validation"),
    )
