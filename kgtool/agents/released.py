"""The released forward passes of MJOLNIR-r and SAVN's base policy, for imported checkpoints.

kgtool's visual models depart from the released code in the previous action: the release feeds the previous
step's action *probabilities* (softmax of the last logits; zeros at the first step) through
``ReLU(Linear(6 -> 10))``; kgtool embeds the action index (``nn.Embedding(7, 10)``, no ReLU). (Dropout, the
other departure, does nothing in evaluation.) MJOLNIR-o has this variant in its own class
(``MjolnirO(prev_action="probs")``, ``kgtool train --prev-action probs``); the visual models get it here.

The models here are kgtool's with the release's previous-action input. As ``MjolnirO(prev_action="probs")``
does, they keep the previous step's probabilities in their recurrent state, ``(h, c, probs)``, so the
evaluator runs them unchanged (it treats the recurrent state as an opaque tuple of (B, ...) tensors).
Everything else is kgtool's code: the graph stream (:class:`~kgtool.agents.visual.GraphStream`) and the
visual embedding (:class:`~kgtool.agents.visual.VisualEmbedding`'s layers) compute what the release computes
(checked against a transcription of the released forward pass in ``tests/train/test_runs_import.py``). The
released adjacency ``A`` is a trained parameter in the release, so the graph stream loads it as its
normalised adjacency (``train_adjacency=True``).

Registered models: ``mjolnir-r-release`` and ``baseline-release`` (SAVN's ``BaseModel``, i.e. its
non-adaptive A3C policy), built by ``kgtool runs import`` (:mod:`kgtool.train.release_import`). They are
meant for evaluating imported weights.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from kgtool.actions import NUM_ACTIONS
from kgtool.agents.base import ObsBatch
from kgtool.agents.policy_head import ACTION_EMBED
from kgtool.agents.registry import register_model
from kgtool.agents.visual import (
    EMBED_DIM,
    HIDDEN,
    IMAGE_CHANNELS,
    TARGET_DIM,
    BaselineModel,
    GraphStream,
    MjolnirR,
    VisualEmbedding,
    _check_features,
    _need,
)


def _with_probs(state: Any, batch: int, hidden: int):
    """Split a released model's recurrent state into ((h, c), previous action probabilities)."""
    if state is None:
        z = torch.zeros(batch, hidden)
        return (z, z.clone()), torch.zeros(batch, NUM_ACTIONS)
    h, c, probs = state
    return (h, c), probs


class ReleasedVisualEmbedding(VisualEmbedding):
    """SAVN's BaseModel embedding with its previous-action input: ``ReLU(Linear(6 -> 10))`` of the probabilities."""

    def __init__(self, word_vectors: torch.Tensor, dropout: float = 0.25):
        super().__init__(word_vectors, dropout)
        self.action = nn.Linear(NUM_ACTIONS, ACTION_EMBED)

    def embed(self, obs: ObsBatch, probs: torch.Tensor) -> torch.Tensor:
        f = _check_features(obs)
        b = f.shape[0]
        img = self.dropout(F.relu(self.image(f)))
        tgt = F.relu(self.target(self.word_vectors[obs.target]))
        act = F.relu(self.action(probs))
        tiled = torch.cat([tgt, act], dim=1)[:, :, None, None].expand(b, TARGET_DIM + ACTION_EMBED, 7, 7)
        x = F.relu(self.pointwise(torch.cat([img, tiled], dim=1)))
        return self.dropout(x).reshape(b, IMAGE_CHANNELS * 49)


class _ReleasedHead:
    """The recurrent head of the released visual models: the state carries the action probabilities."""

    def initial_state(self, batch: int):
        h, c = super().initial_state(batch)  # type: ignore[misc]
        return h, c, torch.zeros(batch, NUM_ACTIONS, dtype=h.dtype)

    def _step(self, x: torch.Tensor, state: Any):
        (h, c), _ = _with_probs(state, x.shape[0], self.hidden_size)  # type: ignore[attr-defined]
        logits, value, (h, c) = self.head(x, (h, c))  # type: ignore[attr-defined]
        return logits, value, (h, c, F.softmax(logits, dim=1).detach())

    def _probs(self, state: Any, batch: int) -> torch.Tensor:
        return _with_probs(state, batch, self.hidden_size)[1]  # type: ignore[attr-defined]


class ReleasedBaseline(_ReleasedHead, BaselineModel):
    """SAVN's ``BaseModel`` (its non-adaptive A3C; SAVN's policy without the test-time gradient steps)."""

    model_name = "baseline-release"
    embed: ReleasedVisualEmbedding

    def __init__(self, word_vectors: torch.Tensor, hidden_size: int = HIDDEN):
        super().__init__(word_vectors, 0.0, hidden_size)
        self.embed = ReleasedVisualEmbedding(word_vectors, 0.0)

    def forward(self, obs: ObsBatch, state: Any = None):
        return self._step(self.embed.embed(obs, self._probs(state, obs.batch_size)), state)


class ReleasedMjolnirR(_ReleasedHead, MjolnirR):
    """MJOLNIR-r as released: the released visual embedding ⊕ MJOLNIR-o's graph stream -> LSTM."""

    model_name = "mjolnir-r-release"
    embed: ReleasedVisualEmbedding

    def __init__(self, word_vectors: torch.Tensor, graph_stream: nn.Module, graph_dim: int = 512,
                 hidden_size: int = HIDDEN):
        super().__init__(word_vectors, graph_stream, graph_dim, 0.0, hidden_size)
        self.embed = ReleasedVisualEmbedding(word_vectors, 0.0)

    def forward(self, obs: ObsBatch, state: Any = None):
        x = torch.cat([self.embed.embed(obs, self._probs(state, obs.batch_size)), self.graph_stream(obs)], dim=1)
        return self._step(x, state)


assert EMBED_DIM == IMAGE_CHANNELS * 49


@register_model("mjolnir-r-release", needs_features=True, graph_input="adjacency",
                description="MJOLNIR-r with the release's forward pass (imported checkpoints)")
def _make_mjolnir_r_release(*, adjacency=None, word_vectors=None, hidden_size=HIDDEN, train_adjacency=True,
                            **_: Any) -> nn.Module:
    _need("mjolnir-r-release", adjacency=adjacency, word_vectors=word_vectors)
    stream = GraphStream(adjacency, word_vectors, train_adjacency=train_adjacency)
    return ReleasedMjolnirR(torch.as_tensor(np.asarray(word_vectors, dtype=np.float32)), stream, stream.out_dim,
                            hidden_size)


@register_model("baseline-release", needs_features=True,
                description="SAVN's BaseModel (non-adaptive A3C) with the release's forward pass (imported)")
def _make_baseline_release(*, word_vectors=None, hidden_size=HIDDEN, **_: Any) -> nn.Module:
    _need("baseline-release", word_vectors=word_vectors)
    return ReleasedBaseline(torch.as_tensor(np.asarray(word_vectors, dtype=np.float32)), hidden_size)
