"""``kgtool runs import``: a released MJOLNIR-o / MJOLNIR-r / SAVN checkpoint as a kgtool run.

The released files (cassieqiuyd/MJOLNIR ``pretrained_models/mjolnir_{o,r}_pretrain.dat``, allenai/savn
``pretrained_models/{savn,nonadaptivea3c}_pretrained.dat``) are ``torch.save(model.state_dict())`` of the
released models. They are read with ``torch.load(weights_only=True)`` (:mod:`kgtool.train.release_files`):
plain tensors only, no code runs. Their parameter names and shapes are mapped onto kgtool's models with the
release's forward pass (MJOLNIR-o: ``mjolnir-o`` with ``prev_action="probs"`` and no dropout; MJOLNIR-r and
SAVN's non-adaptive A3C: :mod:`kgtool.agents.released`; SAVN: kgtool's adaptive ``savn``, which is the
release's network, learned loss and test-time SGD steps), and the result is written as ``runs/<name>/vN``
with one kgtool checkpoint, which ``kgtool eval --run <name>`` evaluates like a trained run.

Name map (release -> kgtool), with V graph nodes, D-dimensional word vectors, H the LSTM size:

========================================  ==========================================================
``A`` (V, V), trained in the release      ``a_hat`` (the normalised adjacency, a parameter)
``all_glove`` (V, D)                      ``word_vectors`` (and the observation's cosine column)
``W0``..``W3``, ``final_mapping``         same names (MJOLNIR-r: under ``graph_stream.net.``)
``embed_action`` Linear(6, 10)            ``embed_action`` (MJOLNIR-o, savn) / ``embed.action`` (visual)
``conv1``, ``embed_glove``, ``pointwise``   ``embed.image``, ``embed.target``, ``embed.pointwise``; savn: same names
``lstm.*``                                ``lstm.*``; MJOLNIR-o's ``weight_ih`` columns reordered from the
                                          release's [context (5V), action (10), graph (512)] to kgtool's
                                          [action, context, graph]
``actor_linear``, ``critic_linear``       ``actor``, ``critic``
SAVN ``ll_tc.ll_temporal_block0.ll_conv1`` ``loss_net.ll_conv1`` (k -> 10, kernel 2)
SAVN ``ll_tc.ll_temporal_block1.ll_conv1`` ``loss_net.ll_conv2`` (10 -> 1, kernel 2, dilation 2)
``action_predict_linear.*``, ``resnet18.*``, SAVN's ``ll_key``, ``ll_linear`` and the blocks' ``ll_conv2``
                                          not used: saved, but never called by the released forward pass
========================================  ==========================================================

SAVN's adaptation is not in its checkpoint: k is read from ``ll_conv1``'s input channels (the release's
``num_steps``, 6), the inner lr (1e-4) and the limit of inner steps per episode (4) are the release's
evaluation settings unless ``--inner-lr`` / ``--gradient-limit`` say otherwise.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.sim.world import BOX_RULES
from kgtool.train.checkpoints import CHECKPOINT_DIR, save_checkpoint
from kgtool.train.release_files import read_adjacency, read_state_dict, read_types, read_vectors

FORMATS = ("mjolnir-o", "mjolnir-r", "savn", "nonadaptive-a3c")
MODEL_OF = {"mjolnir-o": "mjolnir-o", "mjolnir-r": "mjolnir-r-release", "savn": "savn",
            "nonadaptive-a3c": "baseline-release"}
VISUAL_FORMATS = ("mjolnir-r", "savn", "nonadaptive-a3c")
# SAVN's learned loss as its forward pass runs it: TemporalBlock.net applies only ll_conv1 of each block
LL_USED = {"ll_tc.ll_temporal_block0.ll_conv1": "loss_net.ll_conv1",
           "ll_tc.ll_temporal_block1.ll_conv1": "loss_net.ll_conv2"}
# saved by the releases but outside their forward passes (SAVN: ll_key, ll_linear and the blocks' ll_conv2 are
# built and never called)
UNUSED_PREFIXES = ("action_predict_linear.", "resnet18.", "ll_key.", "ll_linear.", "ll_tc.ll_temporal_block0.ll_conv2.",
                   "ll_tc.ll_temporal_block1.ll_conv2.")
#: SAVN's test-time adaptation as its evaluation runs it (utils/flag_parser.py, main_eval.py)
RELEASE_INNER_LR, RELEASE_GRADIENT_LIMIT, RELEASE_K, RELEASE_DROPOUT = 1e-4, 4, 6, 0.25
#: MJOLNIR-o/-r's list_from_raw_obj: several instances of a type -> the mean of their box centres and the area
#: of the box enclosing them (kgtool's own models take the largest instance)
RELEASE_BOX_RULE = "release"
BOX_FORMATS = ("mjolnir-o", "mjolnir-r")


@dataclass(frozen=True)
class ImportConfig:
    """Parameters of ``kgtool runs import``."""

    format: str  # mjolnir-o | mjolnir-r | savn | nonadaptive-a3c
    name: str | None = None  # run name (default: the format)
    episodes: int = 0  # training episodes behind the checkpoint, when known (reports show it)
    inner_lr: float | None = None  # savn: the inner SGD step size (None: the release's 1e-4)
    gradient_limit: int | None = None  # savn: inner steps per episode (None: the release's 4; 0: never adapt)
    box_rule: str | None = None  # mjolnir-o/-r: several instances of a type (None: the release's rule)

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise KgtoolError(f"unknown checkpoint format {self.format!r}; use one of: {', '.join(FORMATS)}")
        if self.episodes < 0:
            raise KgtoolError(f"--episodes must be >= 0, got {self.episodes}")
        if self.format != "savn" and (self.inner_lr is not None or self.gradient_limit is not None):
            raise KgtoolError(f"--inner-lr and --gradient-limit are SAVN's test-time adaptation; --format "
                              f"{self.format} does not adapt")
        if self.inner_lr is not None and not (self.inner_lr >= 0 and self.inner_lr < float("inf")):
            raise KgtoolError(f"--inner-lr must be a finite number >= 0, got {self.inner_lr}")
        if self.gradient_limit is not None and self.gradient_limit < 0:
            raise KgtoolError(f"--gradient-limit must be >= 0, got {self.gradient_limit}")
        if self.box_rule is not None and self.box_rule not in BOX_RULES:
            raise KgtoolError(f"--box-rule must be one of {', '.join(BOX_RULES)}, got {self.box_rule!r}")
        if self.box_rule is not None and self.format not in BOX_FORMATS:
            raise KgtoolError(f"--box-rule is the context vector's rule of MJOLNIR-o/-r; --format {self.format} "
                              f"has no context vector")

    def observation_box_rule(self) -> str:
        """The box rule the imported run's observations use: the release's for its MJOLNIR models."""
        if self.box_rule is not None:
            return self.box_rule
        return RELEASE_BOX_RULE if self.format in BOX_FORMATS else "largest"

    def adaptation(self) -> tuple[float, int]:
        """SAVN's (inner lr, gradient limit), the release's where not given."""
        return (RELEASE_INNER_LR if self.inner_lr is None else float(self.inner_lr),
                RELEASE_GRADIENT_LIMIT if self.gradient_limit is None else int(self.gradient_limit))


# ----------------------------------------------------------------------------------------------- names, shapes
def detect_format(sd: dict[str, Any]) -> str | None:
    """Which released model a state dict is from: mjolnir-o, mjolnir-r, savn, nonadaptive-a3c (SAVN's base
    A3C: SAVN without the learned loss ``ll_*``), or None."""
    graph = "W0.weight" in sd or "A" in sd
    visual = "conv1.weight" in sd
    if graph and visual:
        return "mjolnir-r"
    if graph:
        return "mjolnir-o"
    if visual:
        return "savn" if any(k.startswith("ll_") for k in sd) else "nonadaptive-a3c"
    return None


def loss_steps(sd: dict[str, Any]) -> int:
    """SAVN's k (``num_steps``, the learned loss's input channels), read from its first convolution."""
    w = sd.get("ll_tc.ll_temporal_block0.ll_conv1.weight")
    return int(w.shape[1]) if w is not None and w.ndim == 3 and w.shape[1] > 0 else RELEASE_K


def expected_shapes(fmt: str, v: int, d: int, h: int, k: int = RELEASE_K) -> dict[str, tuple[int, ...]]:
    """The released tensors of a format, with their shapes, for V nodes, D-d word vectors, hidden size H
    (SAVN: and its learned loss over k steps)."""
    shapes: dict[str, tuple[int, ...]] = {}
    f = v + d
    if fmt in ("mjolnir-o", "mjolnir-r"):
        shapes.update({"A": (v, v), "all_glove": (v, d), "W0.weight": (f, f), "W1.weight": (f, f),
                       "W2.weight": (5, f), "W3.weight": (1, 10), "final_mapping.weight": (512, v),
                       "final_mapping.bias": (512,)})
    if fmt in VISUAL_FORMATS:
        shapes.update({"conv1.weight": (64, 512, 1, 1), "conv1.bias": (64,), "embed_glove.weight": (64, d),
                       "embed_glove.bias": (64,), "pointwise.weight": (64, 138, 1, 1), "pointwise.bias": (64,)})
    lstm_in = 10 + 5 * v + 512 if fmt == "mjolnir-o" else 64 * 49 + (512 if fmt == "mjolnir-r" else 0)
    shapes.update({"embed_action.weight": (10, 6), "embed_action.bias": (10,), "lstm.weight_ih": (4 * h, lstm_in),
                   "lstm.weight_hh": (4 * h, h), "lstm.bias_ih": (4 * h,), "lstm.bias_hh": (4 * h,),
                   "actor_linear.weight": (6, h), "actor_linear.bias": (6,), "critic_linear.weight": (1, h),
                   "critic_linear.bias": (1,)})
    if fmt == "savn":  # models/tcn.py: TemporalConvNet(k, [10, 1], kernel_size=2)
        shapes.update({"ll_tc.ll_temporal_block0.ll_conv1.weight": (10, k, 2),
                       "ll_tc.ll_temporal_block0.ll_conv1.bias": (10,),
                       "ll_tc.ll_temporal_block1.ll_conv1.weight": (1, 10, 2),
                       "ll_tc.ll_temporal_block1.ll_conv1.bias": (1,)})
    return shapes


_WHY = {"mjolnir-r": "graph (W0, A) and visual (conv1) tensors", "mjolnir-o": "graph tensors (W0, A) and no conv1",
        "savn": "visual tensors (conv1) and the learned loss ll_*",
        "nonadaptive-a3c": "visual tensors (conv1), no graph and no learned loss ll_*"}


def check_state_dict(path: Path, sd: dict[str, Any], fmt: str, v: int, d: int) -> int:
    """Refuse another model's checkpoint, name missing and mis-shaped tensors (one line); returns H."""
    found = detect_format(sd)
    if found is None:
        raise KgtoolError(f"{path}: not a released MJOLNIR or SAVN checkpoint (no W0.*, A or conv1.* tensors; "
                          f"it has {', '.join(sorted(sd)[:4])}{', ...' if len(sd) > 4 else ''})")
    if found != fmt:
        raise KgtoolError(f"{path}: a {found} checkpoint ({_WHY[found]}), not {fmt}; pass --format {found}")
    hh = sd.get("lstm.weight_hh")
    h = int(hh.shape[1]) if hh is not None and hh.ndim == 2 else 512
    shapes = expected_shapes(fmt, v, d, h, loss_steps(sd))
    missing = [k for k in shapes if k not in sd]
    wrong = [f"{k} {tuple(sd[k].shape)} (expected {shapes[k]})" for k in shapes
             if k in sd and tuple(sd[k].shape) != shapes[k]]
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


def unused_modules(sd: dict[str, Any]) -> list[str]:
    """The released modules a checkpoint saves that its forward pass never calls (``ll_tc``'s by block)."""
    names = set()
    for k in sd:
        if k.startswith(UNUSED_PREFIXES):
            names.add(k.rsplit(".", 1)[0] if k.startswith("ll_tc.") else k.split(".")[0])
    return sorted(names)


# ----------------------------------------------------------------------------------------------- mapping
def kgtool_state_dict(fmt: str, sd: dict[str, Any], word_vectors: np.ndarray) -> dict[str, Any]:
    """The released tensors under kgtool's names (see the module docstring), float32; ``word_vectors`` fill
    the visual embedding's target table (the release looks the target's vector up in its GloVe file)."""
    import torch  # lazy: torch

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
    elif fmt == "savn":  # kgtool's savn keeps the release's module names for the base network
        out["word_vectors"] = torch.as_tensor(np.asarray(word_vectors, dtype=np.float32))
        for k in ("conv1", "embed_glove", "embed_action", "pointwise"):
            out[f"{k}.weight"], out[f"{k}.bias"] = t[f"{k}.weight"], t[f"{k}.bias"]
        for src, dst in LL_USED.items():
            out[f"{dst}.weight"], out[f"{dst}.bias"] = t[f"{src}.weight"], t[f"{src}.bias"]
    else:
        out["embed.word_vectors"] = torch.as_tensor(np.asarray(word_vectors, dtype=np.float32))
        out.update({"embed.image.weight": t["conv1.weight"], "embed.image.bias": t["conv1.bias"],
                    "embed.target.weight": t["embed_glove.weight"], "embed.target.bias": t["embed_glove.bias"],
                    "embed.action.weight": t["embed_action.weight"], "embed.action.bias": t["embed_action.bias"],
                    "embed.pointwise.weight": t["pointwise.weight"], "embed.pointwise.bias": t["pointwise.bias"]})
    return out


def release_state_dict(model_state: dict[str, Any]) -> dict[str, Any]:
    """A kgtool ``mjolnir-o`` state dict (``prev_action="probs"``, the trainer's default) under the released
    MJOLNIR_O's names, shapes and LSTM column order: the inverse of :func:`kgtool_state_dict`, plus the
    ``action_predict_linear`` the release builds (and never calls) as zeros, so its ``load_state_dict`` fits."""
    import torch  # lazy: torch

    t = {k: v.detach().to(torch.float32).clone() for k, v in model_state.items()}
    need = ("a_hat", "word_vectors", "embed_action.weight", "lstm.weight_ih", "W0.weight", "actor.weight")
    missing = [k for k in need if k not in t]
    if missing:
        raise KgtoolError(f"not a kgtool mjolnir-o state dict (no {', '.join(missing)})")
    if t["embed_action.weight"].ndim != 2 or t["embed_action.weight"].shape[1] != 6:
        raise KgtoolError("a mjolnir-o trained with --prev-action index: the release feeds the previous action "
                          "probabilities (train with --prev-action probs)")
    v = t["a_hat"].shape[0]
    # kgtool columns: [action 10 | context 5V | graph 512] -> release [context | action | graph]
    w = t["lstm.weight_ih"]
    out = {"A": t["a_hat"], "all_glove": t["word_vectors"], "embed_action.weight": t["embed_action.weight"],
           "embed_action.bias": t["embed_action.bias"],
           "lstm.weight_ih": torch.cat([w[:, 10:10 + 5 * v], w[:, :10], w[:, 10 + 5 * v:]], dim=1)}
    for k in ("lstm.weight_hh", "lstm.bias_ih", "lstm.bias_hh", "W0.weight", "W1.weight", "W2.weight", "W3.weight",
              "final_mapping.weight", "final_mapping.bias"):
        out[k] = t[k]
    out.update({"actor_linear.weight": t["actor.weight"], "actor_linear.bias": t["actor.bias"],
                "critic_linear.weight": t["critic.weight"], "critic_linear.bias": t["critic.bias"],
                "action_predict_linear.weight": torch.zeros(6, 2 * w.shape[1]),
                "action_predict_linear.bias": torch.zeros(6)})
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
    checkpoint = Path(checkpoint)
    sd = read_state_dict(checkpoint)
    types = read_types(Path(objects) if objects else None)
    notes: list[str] = []
    if cfg.format in ("savn", "nonadaptive-a3c"):
        wv, h, adjacency = _savn_inputs(checkpoint, sd, cfg.format, glove, types, notes)
    else:
        wv, h, adjacency = _mjolnir_inputs(checkpoint, sd, cfg.format, glove, graph, types, notes)
    unused = unused_modules(sd)
    if unused:
        notes.append(f"not used (saved, but outside the released forward pass): {', '.join(unused)}")
    model_name = MODEL_OF[cfg.format]
    inputs = {"types": list(types), "adjacency": adjacency, "adjacency_weighted": adjacency, "word_vectors": wv,
              "train_adjacency": True, "hidden_size": h, "dropout": 0.0, "prev_action": "probs"}
    adapt: dict[str, Any] = {}
    if cfg.format == "savn":
        inner_lr, limit = cfg.adaptation()
        # dropout: the rate the release trained with (evaluation runs without it, as the release's model.eval())
        adapt = {"k": loss_steps(sd), "inner_lr": inner_lr, "gradient_limit": limit}
        inputs.update(adapt, dropout=RELEASE_DROPOUT)
        notes.append(f"test-time adaptation as the release's evaluation: an SGD step of {inner_lr:g} on the learned "
                     f"loss after every {adapt['k']} actions, at most {limit} per episode")
    model = _loaded_model(model_name, inputs, cfg.format, sd, wv)
    name = cfg.name or cfg.format
    params = {"import": asdict(cfg) | {"name": name, "box_rule": cfg.observation_box_rule()} | adapt,
              "model": model_name}
    build = store.begin("runs", name, params=params,
                        inputs={"checkpoint": checkpoint, "glove": glove, "objects": objects, "graph": graph})
    if build.existing is not None and not force:
        return ImportResult(build.existing, True, model_name, notes)
    box_rule = cfg.observation_box_rule()
    config = {"model": model_name, "name": name, "imported": {"format": cfg.format, "checkpoint": str(checkpoint),
                                                              "glove": str(glove) if glove else None,
                                                              "box_rule": box_rule},
              "hidden_size": h, "dropout": inputs["dropout"], "episodes": cfg.episodes} | adapt
    with build as workdir:
        path = save_checkpoint(workdir / CHECKPOINT_DIR, {
            "model_name": model_name, "model_state": model.state_dict(), "optimizer_state": None,
            "episodes": cfg.episodes, "frames": 0, "config": config, "model_inputs": inputs,
            "observation": {"types": list(types), "word_vectors": wv, "box_rule": box_rule}, "validation": None})
        (workdir / "config.json").write_text(json.dumps(config, indent=1) + "\n", encoding="utf-8")
        (workdir / "best.json").write_text(json.dumps({"checkpoint": path.name, "episodes": cfg.episodes,
                                                       "note": "imported release"}, indent=1) + "\n", encoding="utf-8")
        build.extra["imported"] = {"format": cfg.format, "notes": notes}
    assert build.artifact is not None
    return ImportResult(build.artifact, False, model_name, notes)


def _savn_inputs(checkpoint: Path, sd: dict[str, Any], fmt: str, glove: Path | str | None, types: tuple[str, ...],
                 notes: list[str]) -> tuple[np.ndarray, int, np.ndarray]:
    """A SAVN-family checkpoint's word vectors (from ``glove``: it holds none), hidden size and (empty) graph."""
    if glove is None:
        raise KgtoolError(f"--format {fmt} needs --glove (SAVN's thor_glove/glove_map300d.hdf5 or a text "
                          f"table): its checkpoint holds no word vectors")
    wv, absent = read_vectors(Path(glove), types)
    if absent:
        notes.append(f"{len(absent)} of {len(types)} types have no vector in {glove} (they cannot be targets): "
                     f"{', '.join(absent[:8])}{', ...' if len(absent) > 8 else ''}")
    h = check_state_dict(checkpoint, sd, fmt, len(types), wv.shape[1])
    return wv, h, np.zeros((len(types), len(types)), dtype=np.float32)


def _mjolnir_inputs(checkpoint: Path, sd: dict[str, Any], fmt: str, glove: Path | str | None,
                    graph: Path | str | None, types: tuple[str, ...],
                    notes: list[str]) -> tuple[np.ndarray, int, np.ndarray]:
    """A MJOLNIR checkpoint's own word vectors (checked against ``glove`` when given), hidden size and graph
    (its A, binarised; ``graph`` read for the note on how far the trained A moved from it)."""
    import torch  # lazy: torch

    a = sd.get("A")
    v = int(a.shape[0]) if a is not None and a.ndim == 2 else len(types)
    ag = sd.get("all_glove")
    d = int(ag.shape[1]) if ag is not None and ag.ndim == 2 else 300
    if v != len(types):
        raise KgtoolError(f"{checkpoint}: the checkpoint's graph has {v} nodes, the node list has {len(types)}; "
                          f"pass the release's objects.txt as --objects")
    h = check_state_dict(checkpoint, sd, fmt, v, d)
    wv = sd["all_glove"].to(torch.float32).numpy()
    if glove is not None:  # the release's table must be this file's vectors in this node order
        ref, absent = read_vectors(Path(glove), types)
        have = [i for i, t in enumerate(types) if t not in absent]
        if ref.shape[1] != d:
            raise KgtoolError(f"{glove}: {ref.shape[1]}-d vectors, the checkpoint's all_glove is {d}-d")
        bad = [types[i] for i in have if not np.allclose(ref[i], wv[i], atol=1e-4)]
        if bad:
            raise KgtoolError(f"{checkpoint}: all_glove differs from {glove} for {len(bad)} types (first: "
                              f"{bad[0]}); the node order (--objects) or the GloVe file is not the release's")
    adjacency = (sd["A"].to(torch.float32).numpy() != 0).astype(np.float32)
    if graph is not None:
        adjacency = read_adjacency(Path(graph), v)
        from kgtool.agents.mjolnir import normalize_adjacency  # lazy: torch

        diff = float(np.abs(normalize_adjacency(adjacency) - sd["A"].to(torch.float32).numpy()).max())
        notes.append(f"the checkpoint's adjacency A differs from the normalised {Path(graph).name} by up to "
                     f"{diff:.3g} (the release trains A); the checkpoint's A is used")
    return wv, h, adjacency


def _loaded_model(model_name: str, inputs: dict[str, Any], fmt: str, sd: dict[str, Any], wv: np.ndarray):
    """kgtool's released-forward model built from ``inputs``, with the checkpoint's weights mapped onto it."""
    from kgtool.agents.registry import make_model  # lazy: torch

    model = make_model(model_name, **inputs)
    mapped = kgtool_state_dict(fmt, sd, wv)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(mapped))
    if missing:  # a kgtool model change the mapping does not know: a bug, said plainly
        raise KgtoolError(f"internal: the mapping gives no value for {', '.join(missing)} of {model_name}")
    model.load_state_dict({k: mapped[k] for k in expected}, strict=True)
    return model
