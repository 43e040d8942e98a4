"""The recurrent actor-critic head of the A3C models: the released code's initialisation, and the head that
MJOLNIR-o and mjolnir-zs share.

The shared head reads the previous action (its index through an embedding, or, as MJOLNIR-o's release, the
previous step's action probabilities through ``ReLU(Linear(6 -> 10))``) beside what the model makes of the
observation, applies dropout to that LSTM input while training, and steps an ``LSTMCell`` whose
state gives the actor's 6 logits and the critic's value. Its learning pass runs the LSTM over a whole rollout
at once (:func:`kgtool.agents.lstm_sequence.lstm_over_steps`).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from kgtool.actions import NUM_ACTIONS
from kgtool.agents.base import ObsBatch
from kgtool.agents.lstm_sequence import lstm_over_steps
from kgtool.errors import KgtoolError

ACTION_EMBED = 10
PREV_ACTION_MODES = ("index", "probs")


def _norm_col_init(weight: torch.Tensor, std: float) -> None:
    """Columns of unit norm scaled by ``std`` (the A3C actor/critic initialisation of the released code)."""
    with torch.no_grad():
        w = torch.randn_like(weight)
        w *= std / torch.sqrt((w**2).sum(1, keepdim=True))
        weight.copy_(w)


def initial_recurrent_state(batch: int, hidden_size: int, prev_action: str) -> tuple[torch.Tensor, ...]:
    """Zero (h, c) of an LSTM head; with ``prev_action="probs"`` also zero previous action probabilities."""
    z = torch.zeros(batch, hidden_size)
    if prev_action == "probs":
        return z, z.clone(), torch.zeros(batch, NUM_ACTIONS)
    return z, z.clone()


def init_policy_head(lstm: nn.LSTMCell, actor: nn.Linear, critic: nn.Linear) -> None:
    """The released code's initialisation of the LSTM + actor-critic head shared by every A3C model."""
    _norm_col_init(actor.weight, 0.01)
    _norm_col_init(critic.weight, 1.0)
    for lin in (actor, critic):
        nn.init.zeros_(lin.bias)
    for name, p in lstm.named_parameters():
        if "bias" in name:
            nn.init.zeros_(p)


class LstmActorCritic(nn.Module):
    """A model whose LSTM reads the previous action and the model's own view of the observation.

    A subclass builds its own layers, then calls :meth:`build_head` last, and implements :meth:`lstm_parts`.
    Its head's modules are attributes of the model itself (``embed_action``, ``dropout``, ``lstm``, ``actor``,
    ``critic``), registered, and their initial values drawn, after the model's own layers: as when each model
    declared its head itself, so its checkpoints' state_dict keys and a seed's initial weights are unchanged.
    """

    prev_action: str
    dropout_p: float
    embed_action: nn.Embedding | nn.Linear
    dropout: nn.Dropout
    lstm: nn.LSTMCell
    actor: nn.Linear
    critic: nn.Linear

    def build_head(self, input_size: int, hidden_size: int, dropout: float, prev_action: str) -> None:
        """The head's modules, for ``input_size`` LSTM inputs besides the action embedding's 10."""
        if prev_action not in PREV_ACTION_MODES:
            raise KgtoolError(f"prev_action must be one of {', '.join(PREV_ACTION_MODES)}, not {prev_action!r}")
        self.prev_action = prev_action
        if prev_action == "index":
            self.embed_action = nn.Embedding(NUM_ACTIONS + 1, ACTION_EMBED)
        else:  # the release: ReLU(Linear(6 -> 10)) of the previous step's action probabilities
            self.embed_action = nn.Linear(NUM_ACTIONS, ACTION_EMBED)
        self.dropout_p = float(dropout)
        self.dropout = nn.Dropout(dropout)
        self.lstm = nn.LSTMCell(ACTION_EMBED + input_size, hidden_size)
        self.actor = nn.Linear(hidden_size, NUM_ACTIONS)
        self.critic = nn.Linear(hidden_size, 1)
        init_policy_head(self.lstm, self.actor, self.critic)

    def lstm_parts(self, obs: ObsBatch) -> list[torch.Tensor]:
        """What follows the action embedding in the LSTM input: (B, k) tensors, ``input_size`` columns in all."""
        raise NotImplementedError

    # ----- recurrent state -----
    def initial_state(self, batch: int) -> tuple[torch.Tensor, ...]:
        """(h, c); with ``prev_action="probs"`` also the previous step's action probabilities (zeros first)."""
        return initial_recurrent_state(batch, self.lstm.hidden_size, self.prev_action)

    @property
    def lstm_input_size(self) -> int:
        """Width of the LSTM input, the trainer's dropout mask's."""
        return self.lstm.input_size

    # ----- acting -----
    def lstm_input(self, obs: ObsBatch, parts: list[torch.Tensor], prev_probs: torch.Tensor | None
                   ) -> torch.Tensor:
        """The previous action's embedding ⊕ ``parts``, with dropout while training."""
        if self.prev_action == "index":
            action = self.embed_action(obs.prev_action)
        else:
            action = F.relu(self.embed_action(prev_probs))
        joint = torch.cat([action, *parts], dim=1)
        if not self.training:
            return joint
        if obs.dropout_mask is not None:  # the trainer's own mask, so that its learning pass reuses it
            return joint * obs.dropout_mask
        return self.dropout(joint)

    def step(self, obs: ObsBatch, parts: list[torch.Tensor], state):
        """Logits (B, 6), values (B, 1) and the next recurrent state, from the LSTM input's ``parts``."""
        prev_probs = state[2] if self.prev_action == "probs" else None
        h, c = self.lstm(self.lstm_input(obs, parts, prev_probs), (state[0], state[1]))
        logits = self.actor(h)
        if self.prev_action == "probs":
            # detached: the release also back-propagates through the previous step's probabilities, which
            # would tie every step of the learning pass to the one before (docs/train.md)
            return logits, self.critic(h), (h, c, F.softmax(logits, dim=1).detach())
        return logits, self.critic(h), (h, c)

    def forward(self, obs: ObsBatch, state=None):
        if state is None:
            state = self.initial_state(obs.batch_size)
        return self.step(obs, self.lstm_parts(obs), state)

    # ----- the trainer's learning pass -----
    def sequence_extra(self, state) -> torch.Tensor | None:
        """What the learning pass needs from the acting pass's recurrent state at a step (previous probs)."""
        return state[2] if self.prev_action == "probs" else None

    def forward_sequence(self, obs: ObsBatch, valid: torch.Tensor, state0, extra: torch.Tensor | None = None,
                         keep: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits (N, 6) and values (N,) of a whole rollout in one pass.

        ``obs`` holds the N valid steps in time-major order (step t's active rows in ascending order, then
        step t + 1's), ``valid`` (T, B) marks them, ``state0`` is the recurrent state at the rollout's start
        and ``extra`` the concatenated :meth:`sequence_extra` of each step. Equal to calling :meth:`forward`
        step by step with the same dropout masks (tested); with ``prev_action="probs"`` the previous
        probabilities are the ones recorded while acting (detached in both). ``keep`` (T, B) bool: False where
        a row starts a new episode at step t (its recurrent state restarts from zeros; kgtool.train.refill).
        """
        x = self.lstm_input(obs, self.lstm_parts(obs), extra)  # every step at once: one batch of N
        h = lstm_over_steps(self.lstm, x, valid, state0, keep)
        return self.actor(h), self.critic(h).squeeze(1)
