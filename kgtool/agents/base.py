"""What every agent sees and the one interface every model implements.

Models are pure ``torch.nn.Module``s over tensors: they know neither the simulator nor files.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import torch

from kgtool.actions import NUM_ACTIONS


@dataclass
class ObsBatch:
    """A batch of observations, one row per episode.

    ``type_features`` is the per-type part of the context matrix, ``(B, V, 4)``: [visible, box centre x,
    box centre y, box area], centre and area normalised by the image size; when several instances of a type
    are visible, the one with the largest box. ``context`` adds the cosine column: ``(B, V, 5)``.
    """

    context: torch.Tensor  # float32 (B, V, 5): [visible, x, y, area, cosine(type, target)]
    target: torch.Tensor  # int64 (B,): target's index in the vocabulary
    prev_action: torch.Tensor  # int64 (B,): previous action, NO_ACTION (=6) at the first step
    features: torch.Tensor | None = None  # visual models: (B, 512, 7, 7) ResNet-18 conv map
    dropout_mask: torch.Tensor | None = None  # training: the scaled keep-mask of the LSTM input (see run_batch)

    @property
    def batch_size(self) -> int:
        return int(self.target.shape[0])

    @property
    def detected(self) -> torch.Tensor:
        """(B, V) one-hot of the types detected in the frame."""
        return self.context[..., 0]


def build_context(type_features: torch.Tensor, target: torch.Tensor, cosine: torch.Tensor) -> torch.Tensor:
    """The (B, V, 5) context matrix from (B, V, 4) type features, (B,) target indices and (V, V) cosines.

    The cosine column is the cosine similarity of each type's word vector with the target's (MJOLNIR
    fills it for every type, detected or not).
    """
    cos = cosine[:, target].T.unsqueeze(-1).to(type_features.dtype)  # (B, V, 1)
    return torch.cat([type_features, cos], dim=-1)


@runtime_checkable
class Agent(Protocol):
    """observation + recurrent state -> action logits, value, new recurrent state."""

    def initial_state(self, batch: int) -> Any: ...

    def forward(self, obs: ObsBatch, state: Any) -> tuple[torch.Tensor, torch.Tensor, Any]: ...


class RandomAgent(torch.nn.Module):
    """Uniform over the six actions (the paper's Random baseline); no parameters to train."""

    def initial_state(self, batch: int) -> None:
        return None

    def forward(self, obs: ObsBatch, state: Any = None):
        b = obs.batch_size
        return torch.zeros(b, NUM_ACTIONS), torch.zeros(b, 1), state
