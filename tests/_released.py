"""Released checkpoints for the `kgtool runs import` tests: state dicts under the releases' own names and
shapes (cassieqiuyd/MJOLNIR, allenai/savn), and the pieces of the released forward pass they share."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from kgtool.train.release_import import expected_shapes
from kgtool.vocab import DEFAULT_VOCABULARY

V, D, H = len(DEFAULT_VOCABULARY), 300, 512
W = H + 6  # SAVN's learned-loss rows: h_t ⊕ π_t


def released_state_dict(fmt: str, seed: int = 0, hidden: int = H) -> dict[str, torch.Tensor]:
    """Random tensors under the release's names and shapes, plus the unused ones the release saves (SAVN's
    TemporalConvNet builds a second convolution per block, ``ll_key`` and ``ll_linear``, and never calls them)."""
    g = torch.Generator().manual_seed(seed)
    sd = {k: torch.randn(shape, generator=g) * 0.05 for k, shape in expected_shapes(fmt, V, D, hidden).items()}
    if "A" in sd:
        a = (torch.rand(V, V, generator=g) < 0.06).float()
        d = a.sum(1).clamp_min(1).rsqrt()
        sd["A"] = (d[:, None] * a * d[None, :]).T.contiguous()
        sd["all_glove"] = torch.randn(V, D, generator=g)
    lstm_in = sd["lstm.weight_ih"].shape[1]
    sd["action_predict_linear.weight"] = torch.zeros(6, 2 * lstm_in)
    sd["action_predict_linear.bias"] = torch.zeros(6)
    if fmt == "savn":
        w = hidden + 6
        for k in ("ll_tc.ll_temporal_block0.ll_conv1.weight", "ll_tc.ll_temporal_block1.ll_conv1.weight"):
            sd[k] = torch.randn(sd[k].shape, generator=g) * 0.5  # a learned loss whose gradient is not negligible
        sd.update({"ll_key.weight": torch.zeros(w, w), "ll_key.bias": torch.zeros(w),
                   "ll_linear.weight": torch.zeros(w, w), "ll_linear.bias": torch.zeros(w),
                   "ll_tc.ll_temporal_block0.ll_conv2.weight": torch.zeros(10, 10, 2),
                   "ll_tc.ll_temporal_block0.ll_conv2.bias": torch.zeros(10),
                   "ll_tc.ll_temporal_block1.ll_conv2.weight": torch.zeros(1, 1, 2),
                   "ll_tc.ll_temporal_block1.ll_conv2.bias": torch.zeros(1)})
    return sd


def save(sd, path: Path) -> Path:
    torch.save(sd, path)
    return path


def glove_text(path: Path, vectors: np.ndarray) -> Path:
    path.write_text("".join(f"{t} " + " ".join(f"{v:.6f}" for v in row) + "\n"
                            for t, row in zip(DEFAULT_VOCABULARY, vectors)))
    return path


def lstm_step(sd, x, h, c):
    gates = x @ sd["lstm.weight_ih"].T + sd["lstm.bias_ih"] + h @ sd["lstm.weight_hh"].T + sd["lstm.bias_hh"]
    i, f, gg, o = gates.chunk(4, dim=1)
    c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(gg)
    return torch.sigmoid(o) * torch.tanh(c), c


def release_visual(sd, feature, target_vec, probs):
    """SAVN BaseModel's embedding for one frame (its ``params`` branch; no dropout in evaluation): (1, 3136)."""
    glove = F.relu(target_vec[None] @ sd["embed_glove.weight"].T
                   + sd["embed_glove.bias"]).view(1, 64, 1, 1).repeat(1, 1, 7, 7)
    act = F.relu(probs @ sd["embed_action.weight"].T + sd["embed_action.bias"]).view(1, 10, 1, 1).repeat(1, 1, 7, 7)
    img = F.relu(F.conv2d(feature[None], sd["conv1.weight"], sd["conv1.bias"]))
    x = F.relu(F.conv2d(torch.cat([img, glove, act], dim=1), sd["pointwise.weight"], sd["pointwise.bias"]))
    return x.view(1, -1)


# ----------------------------------------------------------------- the release's offline data, by hand
MUG_A, MUG_B, TOASTER = "Mug|+0.50|+0.90|+0.50", "Mug|-0.50|+0.90|+0.50", "Toaster|+0.00|+0.90|+1.00"
S0, S45 = "0.00|0.00|0|0", "0.00|0.00|45|0"


def release_folder(root: Path, boxes_at_s0: dict | None = None) -> Path:
    """One position, 16 states; two mugs and a toaster seen from S0, one mug from S45, nothing elsewhere (and a
    box for Doorway, a type outside the graph with no instance, which both readers ignore)."""
    folder = root / "data" / "thor_v1_offline_data" / "FloorPlan1"
    folder.mkdir(parents=True)
    states = [f"0.00|0.00|{r}|{h}" for r in range(0, 360, 45) for h in (0, 30)]
    links = [{"source": f"0.00|0.00|{r}|{h}", "target": f"0.00|0.00|{(r + 45) % 360}|{h}"}
             for r in range(0, 360, 45) for h in (0, 30)]
    (folder / "graph.json").write_text(json.dumps({"directed": True, "multigraph": False, "graph": {},
                                                   "nodes": [{"id": s} for s in states], "links": links}))
    (folder / "grid.json").write_text(json.dumps([{"x": 0.0, "y": 0.9009992, "z": 0.0}]))
    (folder / "visible_object_map.json").write_text(json.dumps({MUG_A: [S0, S45], MUG_B: [S0], TOASTER: [S0]}))
    bb = {s: {} for s in states}
    bb[S0] = boxes_at_s0 if boxes_at_s0 is not None else {"Mug": [0, 0, 30, 60, 150, 30, 210, 90],
                                                           "Toaster": [100, 100, 160, 130], "Doorway": [1, 2, 3, 4]}
    bb[S45] = {"Mug": [30, 30, 90, 60]}
    (folder / "objects_bb.json").write_text(json.dumps(bb))
    return root / "data"
