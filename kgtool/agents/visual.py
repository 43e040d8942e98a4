"""The visual models of the paper's comparison, as pure torch modules on :class:`~kgtool.agents.base.ObsBatch`.

All three read ``obs.features``, the (B, 512, 7, 7) ResNet-18 conv map of the current frame, and share the
image/target/action embedding of Zhu et al.'s target-driven model as written in SAVN's ``BaseModel``:

* the map -> 1x1 conv to 64 channels (ReLU);
* the target's word vector -> Linear to 64 (ReLU), tiled over 7 x 7;
* the previous action -> embedding of 10 (index 6 = "no action yet"), tiled over 7 x 7;
* the 138 channels -> pointwise conv to 64 (ReLU), dropout, flattened to 3136.

``baseline`` (Zhu et al. 2017): that embedding -> LSTM(512) -> actor (6) and critic (1).
``mjolnir-r``: the same embedding concatenated with MJOLNIR-o's graph-stream embedding (512) -> LSTM.
``scene-priors`` (Yang et al. 2018): class scores of the frame from the encoder's classification head -> 512
and each node's word vector -> 512; node features [class part, word part] (1024) go through three graph
convolutions over the knowledge graph (1024 -> 1024 -> 1024 -> 1), the V node values -> Linear to 512, which
is concatenated with the image/target/action embedding -> LSTM.

The recurrent state is ``(h, c)``, each (B, 512).
"""

from __future__ import annotations

import contextlib
from typing import Any, Callable, Iterator

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from kgtool.actions import NUM_ACTIONS
from kgtool.agents.base import ObsBatch
from kgtool.agents.fastops import lstm_cell
from kgtool.agents.lstm_sequence import lstm_over_steps
from kgtool.agents.mjolnir import MjolnirO, normalize_adjacency
from kgtool.agents.policy_head import init_policy_head
from kgtool.agents.registry import register_model
from kgtool.agents.scene_gcn import SceneGCN
from kgtool.errors import KgtoolError

FEATURE_SHAPE = (512, 7, 7)
HIDDEN = 512
IMAGE_CHANNELS = 64
TARGET_DIM = 64
ACTION_DIM = 10
EMBED_DIM = IMAGE_CHANNELS * 7 * 7  # 3136


def _check_features(obs: ObsBatch) -> torch.Tensor:
    f = obs.features
    if f is None:
        raise ValueError("this visual model needs obs.features, the (B, 512, 7, 7) ResNet-18 conv map")
    if tuple(f.shape[1:]) != FEATURE_SHAPE:
        raise ValueError(f"obs.features has shape {tuple(f.shape)}, expected (B, 512, 7, 7)")
    return f.float()


class VisualEmbedding(nn.Module):
    """Zhu et al.'s image + target + previous-action embedding (SAVN's BaseModel): (B, 3136)."""

    word_vectors: torch.Tensor  # a buffer (register_buffer)

    def __init__(self, word_vectors: torch.Tensor, dropout: float = 0.25):
        super().__init__()
        self.register_buffer("word_vectors", torch.as_tensor(word_vectors, dtype=torch.float32).clone())
        self.image = nn.Conv2d(FEATURE_SHAPE[0], IMAGE_CHANNELS, 1)
        self.target = nn.Linear(self.word_vectors.shape[1], TARGET_DIM)
        self.action: nn.Embedding | nn.Linear = nn.Embedding(NUM_ACTIONS + 1, ACTION_DIM)
        self.pointwise = nn.Conv2d(IMAGE_CHANNELS + TARGET_DIM + ACTION_DIM, IMAGE_CHANNELS, 1)
        self.dropout = nn.Dropout(dropout)

    def forward(self, obs: ObsBatch) -> torch.Tensor:
        f = _check_features(obs)
        b = f.shape[0]
        img = F.relu(self.image(f))
        tgt = F.relu(self.target(self.word_vectors[obs.target]))
        act = self.action(obs.prev_action)
        tiled = torch.cat([tgt, act], dim=1)[:, :, None, None].expand(b, TARGET_DIM + ACTION_DIM, 7, 7)
        x = F.relu(self.pointwise(torch.cat([img, tiled], dim=1))).reshape(b, EMBED_DIM)
        if self.training and obs.dropout_mask is not None:  # the trainer's mask, reused by its learning pass
            return x * obs.dropout_mask
        return self.dropout(x)


class _RecurrentActorCritic(nn.Module):
    """LSTMCell(in_dim -> hidden) followed by the actor (6 logits) and critic (1 value) heads, initialised as
    the released A3C code (and MJOLNIR-o here): normalised columns, 0.01 for the actor, 1.0 for the critic."""

    embed: VisualEmbedding  # set by every subclass

    def __init__(self, in_dim: int, hidden_size: int = HIDDEN):
        super().__init__()
        self.hidden_size = hidden_size
        self.lstm = nn.LSTMCell(in_dim, hidden_size)
        self.actor = nn.Linear(hidden_size, NUM_ACTIONS)
        self.critic = nn.Linear(hidden_size, 1)
        init_policy_head(self.lstm, self.actor, self.critic)

    def initial_state(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        w = self.actor.weight
        z = torch.zeros(batch, self.hidden_size, dtype=w.dtype, device=w.device)
        return z, z.clone()

    def head(self, x: torch.Tensor, state: Any):
        if state is None:
            state = self.initial_state(x.shape[0])
        h, c = lstm_cell(x, state, self.lstm)  # = self.lstm(x, state), cheaper backward
        return self.actor(h), self.critic(h), (h, c)

    # ----- the trainer's learning pass (kgtool.train.rollout._run_batch_sequence) -----
    @property
    def dropout_p(self) -> float:
        return float(self.embed.dropout.p)

    @property
    def lstm_input_size(self) -> int:
        """Width of the trainer's dropout mask: the visual embedding (the part of the input with dropout)."""
        return EMBED_DIM

    def sequence_extra(self, state) -> None:
        return None

    def lstm_inputs(self, obs: ObsBatch) -> torch.Tensor:
        raise NotImplementedError

    def forward_sequence(self, obs: ObsBatch, valid: torch.Tensor, state0, extra=None, keep=None):
        """Logits (N, 6) and values (N,) of a rollout's N valid steps (time-major) in one pass: the embedding
        and the LSTM input projection of every step at once, then the recurrence; equal to :meth:`forward`
        step by step with the same dropout masks (tested). ``keep``: as MJOLNIR-o's (kgtool.train.refill)."""
        x = self.lstm_inputs(obs)
        h = lstm_over_steps(self.lstm, x, valid, state0, keep)
        return self.actor(h), self.critic(h).squeeze(1)


class BaselineModel(_RecurrentActorCritic):
    """Zhu et al. (2017), as SAVN's non-adaptive A3C: ResNet features + target word vector, no graph."""

    model_name = "baseline"

    def __init__(self, word_vectors: torch.Tensor, dropout: float = 0.25, hidden_size: int = HIDDEN):
        super().__init__(EMBED_DIM, hidden_size)
        self.embed = VisualEmbedding(word_vectors, dropout)

    def lstm_inputs(self, obs: ObsBatch) -> torch.Tensor:
        return self.embed(obs)

    def forward(self, obs: ObsBatch, state: Any = None):
        return self.head(self.lstm_inputs(obs), state)


class GraphStream(nn.Module):
    """MJOLNIR-o's Contextualized Graph Network alone: (B, V, 5) context -> (B, 512) graph embedding.

    It *is* the training stage's :class:`~kgtool.agents.mjolnir.MjolnirO` with its recurrent head removed, so
    MJOLNIR-r and MJOLNIR-o compute the graph embedding with the same code (and the same per-rollout cache).
    """

    def __init__(self, adjacency, word_vectors, train_adjacency: bool = False, graph_dim: int = 512):
        super().__init__()
        net = MjolnirO(np.asarray(adjacency), np.asarray(word_vectors, dtype=np.float32),
                       graph_embedding=graph_dim, use_context_layer=True, train_adjacency=train_adjacency)
        for unused in ("lstm", "actor", "critic", "embed_action", "dropout"):
            delattr(net, unused)
        self.net = net
        self.out_dim = graph_dim

    def forward(self, obs: ObsBatch) -> torch.Tensor:
        return self.net.graph_embedding(obs.context)

    def rollout_cache(self):
        return self.net.rollout_cache()


class MjolnirR(_RecurrentActorCritic):
    """MJOLNIR-r: the visual embedding (3136) ⊕ MJOLNIR-o's graph-stream embedding (512) -> LSTM.

    ``graph_stream`` maps an ObsBatch to (B, graph_dim); the registry gives it :class:`GraphStream`.
    """

    model_name = "mjolnir-r"

    def __init__(self, word_vectors: torch.Tensor, graph_stream: nn.Module, graph_dim: int = 512,
                 dropout: float = 0.25, hidden_size: int = HIDDEN):
        super().__init__(EMBED_DIM + graph_dim, hidden_size)
        self.embed = VisualEmbedding(word_vectors, dropout)
        self.graph_stream = graph_stream

    def lstm_inputs(self, obs: ObsBatch) -> torch.Tensor:
        return torch.cat([self.embed(obs), self.graph_stream(obs)], dim=1)

    def forward(self, obs: ObsBatch, state: Any = None):
        return self.head(self.lstm_inputs(obs), state)

    @contextlib.contextmanager
    def rollout_cache(self) -> Iterator[None]:
        """The graph stream's per-rollout cache (weights must not change inside the block)."""
        cache = getattr(self.graph_stream, "rollout_cache", None)
        if cache is None:
            yield
            return
        with cache():
            yield


class ScenePriorsModel(_RecurrentActorCritic):
    """Scene Priors (Yang et al. 2018): visual embedding (3136) ⊕ scene-prior GCN embedding (512) -> LSTM."""

    model_name = "scene-priors"

    def __init__(self, word_vectors: torch.Tensor, adjacency: torch.Tensor, class_weight: torch.Tensor,
                 class_bias: torch.Tensor, class_activation: str = "softmax", dropout: float = 0.25,
                 hidden_size: int = HIDDEN, precision: str = "float32"):
        super().__init__(EMBED_DIM + HIDDEN, hidden_size)
        self.embed = VisualEmbedding(word_vectors, dropout)
        self.gcn = SceneGCN(word_vectors, adjacency, class_weight, class_bias, class_activation,
                            precision=precision)

    def lstm_inputs(self, obs: ObsBatch) -> torch.Tensor:
        return torch.cat([self.embed(obs), self.gcn(_check_features(obs))], dim=1)

    def forward(self, obs: ObsBatch, state: Any = None):
        return self.head(self.lstm_inputs(obs), state)

    def rollout_cache(self):
        """The GCN's per-rollout cache (weights must not change inside the block)."""
        return self.gcn.rollout_cache()


#: Names the registry maps to these classes.
VISUAL_MODELS: dict[str, Callable[..., nn.Module]] = {
    "baseline": BaselineModel,
    "mjolnir-r": MjolnirR,
    "scene-priors": ScenePriorsModel,
}


# ----- registration in the training stage's model registry -----
def _need(name: str, **inputs: Any) -> None:
    missing = [k for k, v in inputs.items() if v is None]
    if missing:
        raise KgtoolError(f"model {name} needs {', '.join(missing)}")


# default_lr: two 20,000-episode trials through kgtool pipeline (BENCHMARKS.md, "Learning-rate trials"): best
# validation SR 29 % at 5e-4, 16 % at 2e-3.
@register_model("baseline", needs_features=True, default_lr=5e-4,
                description="Zhu et al. 2017: ResNet-18 features + target word vector, A3C LSTM, no graph")
def _make_baseline(*, word_vectors=None, dropout=0.25, hidden_size=HIDDEN, **_: Any) -> nn.Module:
    _need("baseline", word_vectors=word_vectors)
    return BaselineModel(torch.as_tensor(np.asarray(word_vectors, dtype=np.float32)), dropout, hidden_size)


@register_model("mjolnir-r", needs_features=True, graph_input="adjacency", default_lr=5e-4,
                description="MJOLNIR-r: ResNet-18 features + target + action, with MJOLNIR-o's graph stream")
def _make_mjolnir_r(*, adjacency=None, word_vectors=None, train_adjacency=False, dropout=0.25,
                    hidden_size=HIDDEN, **_: Any) -> nn.Module:
    _need("mjolnir-r", adjacency=adjacency, word_vectors=word_vectors)
    stream = GraphStream(adjacency, word_vectors, train_adjacency=train_adjacency)
    return MjolnirR(torch.as_tensor(np.asarray(word_vectors, dtype=np.float32)), stream, stream.out_dim,
                    dropout, hidden_size)


# default_lr: at 2e-3 scene-priors did not learn in 20,000 episodes (validation 18 % at best, training success
# 10-13 % throughout); at 5e-4 its validation SR rose 12 / 21 / 28 / 23 % at 5k-20k episodes (BENCHMARKS.md,
# "Learning-rate trials").
@register_model("scene-priors", needs_features=True, graph_input="adjacency", default_lr=5e-4,
                description="Yang et al. 2018: encoder class scores + word vectors, 3 GCN layers, A3C LSTM")
def _make_scene_priors(*, adjacency=None, word_vectors=None, class_head=None, dropout=0.25,
                       hidden_size=HIDDEN, precision="float32", **_: Any) -> nn.Module:
    """``class_head``: the encoder's classification head, ``{"weight": (C, 512), "bias": (C,),
    "activation": "softmax" | "sigmoid"}`` (:meth:`kgtool.vision.feature_set.FeatureSet.model_inputs`)."""
    _need("scene-priors", adjacency=adjacency, word_vectors=word_vectors)
    if class_head is None:
        raise KgtoolError("model scene-priors needs the encoder's class head (class_head; the trainer passes "
                          "FeatureSet.model_inputs() of the features artifact)")
    adj = torch.from_numpy(normalize_adjacency(np.asarray(adjacency)))
    return ScenePriorsModel(torch.as_tensor(np.asarray(word_vectors, dtype=np.float32)), adj,
                            torch.as_tensor(class_head["weight"]), torch.as_tensor(class_head["bias"]),
                            class_head.get("activation", "softmax"), dropout, hidden_size, precision)
