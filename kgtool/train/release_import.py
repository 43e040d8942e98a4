"""``kgtool runs import``: a released MJOLNIR-o / MJOLNIR-r / SAVN checkpoint as a kgtool run.

The released files (cassieqiuyd/MJOLNIR ``pretrained_models/mjolnir_{o,r}_pretrain.dat``, allenai/savn
``pretrained_models/{savn,nonadaptivea3c}_pretrained.dat``) are ``torch.save(model.state_dict())`` of the
released models. They are read with ``torch.load(weights_only=True)``: plain tensors only, no code runs.
Their parameter names and shapes are mapped onto kgtool's models with the release's forward pass (MJOLNIR-o:
``mjolnir-o`` with ``prev_action="probs"`` and no dropout; MJOLNIR-r and SAVN: :mod:`kgtool.agents.released`),
and the result is written as ``runs/<name>/vN`` with one kgtool checkpoint,
which ``kgtool eval --run <name>`` evaluates like a trained run.

Name map (release -> kgtool), with V graph nodes, D-dimensional word vectors, H the LSTM size:

========================================  ==========================================================
``A`` (V, V), trained in the release      ``a_hat`` (the normalised adjacency, a parameter)
``all_glove`` (V, D)                      ``word_vectors`` (and the observation's cosine column)
``W0``..``W3``, ``final_mapping``         same names (MJOLNIR-r: under ``graph_stream.net.``)
``embed_action`` Linear(6, 10)            ``embed_action`` (MJOLNIR-o) / ``embed.action`` (visual)
``conv1``, ``embed_glove``, ``pointwise``   ``embed.image``, ``embed.target``, ``embed.pointwise``
``lstm.*``                                ``lstm.*``; MJOLNIR-o's ``weight_ih`` columns reordered from the
                                          release's [context (5V), action (10), graph (512)] to kgtool's
                                          [action, context, graph]
``actor_linear``, ``critic_linear``       ``actor``, ``critic``
``action_predict_linear.*``, ``resnet18.*``, SAVN's ``ll_*``   not used (not in the released forward pass; SAVN's
                                          learned loss drives its test-time gradient steps, which kgtool does not run)
========================================  ==========================================================
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError

FORMATS = ("mjolnir-o", "mjolnir-r", "savn")
MODEL_OF = {"mjolnir-o": "mjolnir-o", "mjolnir-r": "mjolnir-r-release", "savn": "baseline-release"}
GRAPH_KEYS = ("A", "all_glove", "W0.weight", "W1.weight", "W2.weight", "W3.weight", "final_mapping.weight",
              "final_mapping.bias")
VISUAL_KEYS = ("conv1.weight", "conv1.bias", "embed_glove.weight", "embed_glove.bias", "pointwise.weight",
               "pointwise.bias")
HEAD_KEYS = ("embed_action.weight", "embed_action.bias", "lstm.weight_ih", "lstm.weight_hh", "lstm.bias_ih",
             "lstm.bias_hh", "actor_linear.weight", "actor_linear.bias", "critic_linear.weight", "critic_linear.bias")
UNUSED_PREFIXES = ("action_predict_linear.", "resnet18.", "ll_key.", "ll_linear.", "ll_tc.")


@dataclass(frozen=True)
class ImportConfig:
    """Parameters of ``kgtool runs import``."""

    format: str  # mjolnir-o | mjolnir-r | savn
    name: str | None = None  # run name (default: the format)
    episodes: int = 0  # training episodes behind the checkpoint, when known (reports show it)

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise KgtoolError(f"unknown checkpoint format {self.format!r}; use one of: {', '.join(FORMATS)}")
        if self.episodes < 0:
            raise KgtoolError(f"--episodes must be >= 0, got {self.episodes}")


# ----------------------------------------------------------------------------------------------- reading
def read_state_dict(path: Path) -> dict[str, Any]:
    """The tensors of a released checkpoint (``weights_only``: nothing in the file runs)."""
    import pickle
    import warnings
    import zipfile

    import torch

    path = Path(path)
    if not path.is_file():
        raise KgtoolError(f"{path}: checkpoint not found")
    from kgtool.train.checkpoints import _safe_globals  # kgtool's own checkpoints (numpy inside) are recognised

    try:
        with torch.serialization.safe_globals(_safe_globals()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        import re

        m = re.search(r"GLOBAL ([\w.]+)", str(exc))
        what = f"calls or builds {m.group(1)}" if m else "holds objects other than tensors"
        raise KgtoolError(f"{path}: refused: the file {what}, which a released checkpoint (plain tensors) never "
                          f"does; nothing of it was run") from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, ValueError, OSError, TypeError, KeyError, IndexError,
            AttributeError, UnicodeDecodeError) as exc:
        first = (str(exc).splitlines() or [""])[0][:120]
        raise KgtoolError(f"{path}: corrupt checkpoint ({type(exc).__name__}: {first})") from None
    if isinstance(data, dict) and str(data.get("format", "")).startswith("kgtool-"):
        raise KgtoolError(f"{path}: this is a kgtool training checkpoint, not a released one; evaluate its run "
                          f"with kgtool eval --run (or --checkpoint FILE)")
    if isinstance(data, dict):
        for key in ("state_dict", "model", "model_state"):
            if isinstance(data.get(key), dict):
                data = data[key]
                break
    if not isinstance(data, dict) or not data or not all(isinstance(v, torch.Tensor) for v in data.values()):
        raise KgtoolError(f"{path}: not a state dict of tensors (a released MJOLNIR/SAVN checkpoint is one)")
    return {str(k).removeprefix("module."): v for k, v in data.items()}


def detect_format(sd: dict[str, Any]) -> str | None:
    """Which released model a state dict is from: mjolnir-o, mjolnir-r, savn (SAVN or its base A3C), or None."""
    graph = "W0.weight" in sd or "A" in sd
    visual = "conv1.weight" in sd
    if graph and visual:
        return "mjolnir-r"
    if graph:
        return "mjolnir-o"
    if visual:
        return "savn"
    return None


def expected_shapes(fmt: str, v: int, d: int, h: int) -> dict[str, tuple[int, ...]]:
    """The released tensors of a format, with their shapes, for V nodes, D-d word vectors, hidden size H."""
    shapes: dict[str, tuple[int, ...]] = {}
    f = v + d
    if fmt in ("mjolnir-o", "mjolnir-r"):
        shapes.update({"A": (v, v), "all_glove": (v, d), "W0.weight": (f, f), "W1.weight": (f, f),
                       "W2.weight": (5, f), "W3.weight": (1, 10), "final_mapping.weight": (512, v),
                       "final_mapping.bias": (512,)})
    if fmt in ("mjolnir-r", "savn"):
        shapes.update({"conv1.weight": (64, 512, 1, 1), "conv1.bias": (64,), "embed_glove.weight": (64, d),
                       "embed_glove.bias": (64,), "pointwise.weight": (64, 138, 1, 1), "pointwise.bias": (64,)})
    lstm_in = {"mjolnir-o": 10 + 5 * v + 512, "mjolnir-r": 64 * 49 + 512, "savn": 64 * 49}[fmt]
    shapes.update({"embed_action.weight": (10, 6), "embed_action.bias": (10,), "lstm.weight_ih": (4 * h, lstm_in),
                   "lstm.weight_hh": (4 * h, h), "lstm.bias_ih": (4 * h,), "lstm.bias_hh": (4 * h,),
                   "actor_linear.weight": (6, h), "actor_linear.bias": (6,), "critic_linear.weight": (1, h),
                   "critic_linear.bias": (1,)})
    return shapes


def check_state_dict(path: Path, sd: dict[str, Any], fmt: str, v: int, d: int) -> int:
    """Refuse another model's checkpoint, name missing and mis-shaped tensors (one line); returns H."""
    found = detect_format(sd)
    if found is None:
        raise KgtoolError(f"{path}: not a released MJOLNIR or SAVN checkpoint (no W0.*, A or conv1.* tensors; "
                          f"it has {', '.join(sorted(sd)[:4])}{', ...' if len(sd) > 4 else ''})")
    if found != fmt:
        why = {"mjolnir-r": "graph (W0, A) and visual (conv1) tensors", "mjolnir-o": "graph tensors (W0, A) and no conv1",
               "savn": "visual tensors (conv1) and no graph"}[found]
        raise KgtoolError(f"{path}: a {found} checkpoint ({why}), not {fmt}; pass --format {found}")
    hh = sd.get("lstm.weight_hh")
    h = int(hh.shape[1]) if hh is not None and hh.ndim == 2 else 512
    shapes = expected_shapes(fmt, v, d, h)
    missing = [k for k in shapes if k not in sd]
    wrong = [f"{k} {tuple(sd[k].shape)} (expected {shapes[k]})" for k in shapes if k in sd and tuple(sd[k].shape) != shapes[k]]
    unknown = [k for k in sd if k not in shapes and not k.startswith(UNUSED_PREFIXES)]
    problems = []
    if missing:
        problems.append(f"missing {', '.join(missing)}")
    if wrong:
        problems.append(f"wrong shape {'; '.join(wrong)}")
    if unknown:
        problems.append(f"unexpected {', '.join(unknown[:6])}{', ...' if len(unknown) > 6 else ''}")
    if problems:
        raise KgtoolError(f"{path}: does not fit the released {fmt} ({v} nodes, {d}-d vectors): {'; '.join(problems)}")
    return h


def read_vectors(path: Path, types: tuple[str, ...]) -> tuple[np.ndarray, list[str]]:
    """Word vectors for ``types`` from a per-type table: SAVN/MJOLNIR's HDF5 (one dataset per type name) or
    text lines ``Type v1 ... vD``. Returns (V, D) float32 (zero rows for types absent) and the absent types."""
    path = Path(path)
    if not path.is_file():
        raise KgtoolError(f"{path}: word-vector file not found")
    table: dict[str, np.ndarray] = {}
    if path.suffix in (".hdf5", ".h5"):
        import h5py

        try:
            with h5py.File(path, "r") as f:
                for t in types:
                    if t in f:
                        table[t] = np.asarray(f[t][()], dtype=np.float32).reshape(-1)
        except OSError as exc:
            raise KgtoolError(f"{path}: cannot read HDF5 ({exc})") from None
    else:
        from kgtool.jsonio import read_text

        wanted = set(types)
        for i, line in enumerate(read_text(path).splitlines(), 1):
            parts = line.split()
            if len(parts) > 1 and parts[0] in wanted:
                try:
                    table[parts[0]] = np.array(parts[1:], dtype=np.float32)
                except ValueError:
                    raise KgtoolError(f"{path}: line {i}: not numbers after {parts[0]!r}") from None
    if not table:
        raise KgtoolError(f"{path}: none of the {len(types)} types has a vector here (expected type names as keys)")
    dims = {len(x) for x in table.values()}
    if len(dims) != 1:
        raise KgtoolError(f"{path}: vectors of different lengths {sorted(dims)}")
    d = dims.pop()
    out = np.zeros((len(types), d), dtype=np.float32)
    absent = []
    for i, t in enumerate(types):
        if t in table:
            out[i] = table[t]
        else:
            absent.append(t)
    return out, absent


def read_types(path: Path | None) -> tuple[str, ...]:
    """The node order: ``objects.txt`` (one type per line, the release's ``data/gcn/objects.txt``), or kgtool's
    vocabulary (MJOLNIR's 101 types in MJOLNIR's order)."""
    if path is None:
        from kgtool.vocab import DEFAULT_VOCABULARY

        return tuple(DEFAULT_VOCABULARY)
    from kgtool.jsonio import read_text

    types = tuple(t.strip() for t in read_text(Path(path)).splitlines() if t.strip())
    if not types or len(set(types)) != len(types):
        raise KgtoolError(f"{path}: expected one distinct type name per line")
    return types


# ----------------------------------------------------------------------------------------------- mapping
def kgtool_state_dict(fmt: str, sd: dict[str, Any], word_vectors: np.ndarray) -> dict[str, Any]:
    """The released tensors under kgtool's names (see the module docstring), float32; ``word_vectors`` fill
    the visual embedding's target table (the release looks the target's vector up in its GloVe file)."""
    import torch

    t = {k: v.detach().to(torch.float32).clone() for k, v in sd.items()}
    out: dict[str, Any] = {}
    head = {"lstm.weight_ih": "lstm.weight_ih", "lstm.weight_hh": "lstm.weight_hh", "lstm.bias_ih": "lstm.bias_ih",
            "lstm.bias_hh": "lstm.bias_hh", "actor_linear.weight": "actor.weight", "actor_linear.bias": "actor.bias",
            "critic_linear.weight": "critic.weight", "critic_linear.bias": "critic.bias"}
    for src, dst in head.items():
        out[dst] = t[src]
    if fmt in ("mjolnir-o", "mjolnir-r"):
        g = "" if fmt == "mjolnir-o" else "graph_stream.net."
        a, wv = t["A"], t["all_glove"]
        out.update({f"{g}a_hat": a, f"{g}word_vectors": wv, f"{g}a_wv": a @ wv})
        for k in ("W0.weight", "W1.weight", "W2.weight", "W3.weight", "final_mapping.weight", "final_mapping.bias"):
            out[g + k] = t[k]
    if fmt == "mjolnir-o":
        out["embed_action.weight"], out["embed_action.bias"] = t["embed_action.weight"], t["embed_action.bias"]
        v = t["A"].shape[0]
        w = t["lstm.weight_ih"]  # release columns: [context 5V | action 10 | graph 512] -> [action | context | graph]
        out["lstm.weight_ih"] = torch.cat([w[:, 5 * v:5 * v + 10], w[:, :5 * v], w[:, 5 * v + 10:]], dim=1)
    else:
        out["embed.word_vectors"] = torch.as_tensor(np.asarray(word_vectors, dtype=np.float32))
        out.update({"embed.image.weight": t["conv1.weight"], "embed.image.bias": t["conv1.bias"],
                    "embed.target.weight": t["embed_glove.weight"], "embed.target.bias": t["embed_glove.bias"],
                    "embed.action.weight": t["embed_action.weight"], "embed.action.bias": t["embed_action.bias"],
                    "embed.pointwise.weight": t["pointwise.weight"], "embed.pointwise.bias": t["pointwise.bias"]})
    return out


@dataclass
class ImportResult:
    """What ``kgtool runs import`` returns."""

    artifact: Artifact
    reused: bool
    model_name: str
    notes: list[str]


def import_release(store: ArtifactStore, cfg: ImportConfig, checkpoint: Path | str, glove: Path | str | None = None,
                   objects: Path | str | None = None, graph: Path | str | None = None,
                   force: bool = False) -> ImportResult:
    """Map a released checkpoint onto kgtool's released-forward model and write ``runs/<name>/vN``."""
    import torch

    from kgtool.agents.registry import make_model
    from kgtool.train.checkpoints import CHECKPOINT_DIR, save_checkpoint

    checkpoint = Path(checkpoint)
    sd = read_state_dict(checkpoint)
    types = read_types(Path(objects) if objects else None)
    notes: list[str] = []
    if cfg.format == "savn":
        if glove is None:
            raise KgtoolError("--format savn needs --glove (SAVN's thor_glove/glove_map300d.hdf5 or a text table): "
                              "its checkpoint holds no word vectors")
        wv, absent = read_vectors(Path(glove), types)
        if absent:
            notes.append(f"{len(absent)} of {len(types)} types have no vector in {glove} (they cannot be targets): "
                         f"{', '.join(absent[:8])}{', ...' if len(absent) > 8 else ''}")
        h = check_state_dict(checkpoint, sd, cfg.format, len(types), wv.shape[1])
        adjacency = np.zeros((len(types), len(types)), dtype=np.float32)
    else:
        a = sd.get("A")
        v = int(a.shape[0]) if a is not None and a.ndim == 2 else len(types)
        ag = sd.get("all_glove")
        d = int(ag.shape[1]) if ag is not None and ag.ndim == 2 else 300
        if v != len(types):
            raise KgtoolError(f"{checkpoint}: the checkpoint's graph has {v} nodes, the node list has {len(types)}; "
                              f"pass the release's objects.txt as --objects")
        h = check_state_dict(checkpoint, sd, cfg.format, v, d)
        wv = sd["all_glove"].to(torch.float32).numpy()
        if glove is not None:  # the release's table must be this file's vectors in this node order
            ref, absent = read_vectors(Path(glove), types)
            have = [i for i, t in enumerate(types) if t not in absent]
            if ref.shape[1] != d:
                raise KgtoolError(f"{glove}: {ref.shape[1]}-d vectors, the checkpoint's all_glove is {d}-d")
            bad = [types[i] for i in have if not np.allclose(ref[i], wv[i], atol=1e-4)]
            if bad:
                raise KgtoolError(f"{checkpoint}: all_glove differs from {glove} for {len(bad)} types (first: {bad[0]}); "
                                  f"the node order (--objects) or the GloVe file is not the release's")
        adjacency = (sd["A"].to(torch.float32).numpy() != 0).astype(np.float32)
        if graph is not None:
            adjacency = _read_adjacency(Path(graph), v)
            from kgtool.agents.mjolnir import normalize_adjacency

            diff = float(np.abs(normalize_adjacency(adjacency) - sd["A"].to(torch.float32).numpy()).max())
            notes.append(f"the checkpoint's adjacency A differs from the normalised {Path(graph).name} by up to {diff:.3g} "
                         f"(the release trains A); the checkpoint's A is used")
    unused = sorted({k.split(".")[0] for k in sd if k.startswith(UNUSED_PREFIXES)})
    if unused:
        notes.append(f"not used (outside the released policy's forward pass): {', '.join(unused)}"
                     + (" (SAVN's learned loss: kgtool runs no test-time gradient steps)" if "ll_tc" in unused else ""))
    model_name = MODEL_OF[cfg.format]
    inputs = {"types": list(types), "adjacency": adjacency, "adjacency_weighted": adjacency, "word_vectors": wv,
              "train_adjacency": True, "hidden_size": h, "dropout": 0.0, "prev_action": "probs"}
    model = make_model(model_name, **inputs)
    mapped = kgtool_state_dict(cfg.format, sd, wv)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(mapped))
    if missing:  # a kgtool model change the mapping does not know: a bug, said plainly
        raise KgtoolError(f"internal: the mapping gives no value for {', '.join(missing)} of {model_name}")
    model.load_state_dict({k: mapped[k] for k in expected}, strict=True)
    name = cfg.name or cfg.format
    params = {"import": asdict(cfg) | {"name": name}, "model": model_name}
    build = store.begin("runs", name, params=params,
                        inputs={"checkpoint": checkpoint, "glove": glove, "objects": objects, "graph": graph})
    if build.existing is not None and not force:
        return ImportResult(build.existing, True, model_name, notes)
    config = {"model": model_name, "name": name, "imported": {"format": cfg.format, "checkpoint": str(checkpoint),
                                                              "glove": str(glove) if glove else None},
              "hidden_size": h, "dropout": 0.0, "episodes": cfg.episodes}
    with build as workdir:
        path = save_checkpoint(workdir / CHECKPOINT_DIR, {
            "model_name": model_name, "model_state": model.state_dict(), "optimizer_state": None,
            "episodes": cfg.episodes, "frames": 0, "config": config, "model_inputs": inputs,
            "observation": {"types": list(types), "word_vectors": wv}, "validation": None})
        (workdir / "config.json").write_text(json.dumps(config, indent=1) + "\n", encoding="utf-8")
        (workdir / "best.json").write_text(json.dumps({"checkpoint": path.name, "episodes": cfg.episodes,
                                                       "note": "imported release"}, indent=1) + "\n", encoding="utf-8")
        build.extra["imported"] = {"format": cfg.format, "notes": notes}
    assert build.artifact is not None
    return ImportResult(build.artifact, False, model_name, notes)


def _read_adjacency(path: Path, v: int) -> np.ndarray:
    """A 0/1 (or count) adjacency in node order: ``.npy``, or the release's ``adjmat.dat`` (a torch file)."""
    if not path.is_file():
        raise KgtoolError(f"{path}: graph file not found")
    if path.suffix == ".npy":
        try:
            a = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise KgtoolError(f"{path}: cannot read ({exc})") from None
    else:
        a = np.asarray(read_state_dict_like(path))
    if a.shape != (v, v):
        raise KgtoolError(f"{path}: adjacency of shape {a.shape}, expected ({v}, {v})")
    return a.astype(np.float32)


def read_state_dict_like(path: Path):
    """A tensor or array saved with torch.save (the release's adjmat.dat), read with weights_only."""
    import torch

    from kgtool.train.checkpoints import _safe_globals  # the release saved a numpy array: numpy's rebuilders only

    try:
        with torch.serialization.safe_globals(_safe_globals()):
            obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any failure of a foreign file is one line
        raise KgtoolError(f"{path}: cannot read as a tensor file ({type(exc).__name__}); convert it to .npy") from None
    return obj.numpy() if hasattr(obj, "numpy") else obj
