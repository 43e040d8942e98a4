"""The configuration of one training run (written whole into the run's config.json and manifest)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Mapping, Sequence

from kgtool.cores import available_cores
from kgtool.embeddings.transform import parse_vector_mode
from kgtool.errors import KgtoolError
from kgtool.graph.controls import CONTROLS as GRAPH_CONTROLS
from kgtool.vocab import DEFAULT_ROOMS, DEFAULT_VOCABULARY, expand_target_splits, room_by_name

PAPER_EPISODES = 3_000_000


default_workers = available_cores  # the machine's cores (those this process may use)
DEFAULT_LR = 3e-3  # the learning rate of models without their own default_lr (16 refilled rows, linear decay)


def default_lr(model: str) -> float:
    """The registry's ``default_lr`` of ``model`` (kgtool.agents.registry), else :data:`DEFAULT_LR`."""
    try:
        from kgtool.agents.registry import model_spec  # lazy: torch, only when a config leaves lr unset

        lr = model_spec(model).default_lr
    except KgtoolError:  # an unknown model is reported by the trainer, with the known names
        lr = None
    return DEFAULT_LR if lr is None else float(lr)


def default_envs_per_worker(model: str) -> int:
    """16 rows (refilled), or 8 episodes for a model with its own episode loop (the registry's ``rollout``)."""
    try:
        from kgtool.agents.registry import model_spec  # lazy: torch, only when a config leaves it unset

        own_loop = bool(model_spec(model).rollout)
    except KgtoolError:
        own_loop = False
    return 8 if own_loop else 16


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run.

    Defaults are the paper's (Appendix D, released code) except where a budget of CPU-hours asks otherwise,
    chosen on the validation floorplans with ``benchmarks/time_to_quality.py`` (BENCHMARKS.md, "time to
    quality"): the learning rate, episodes per update, validation size and checkpoint interval. The paper's
    own values are ``--preset paper`` (:data:`PRESETS`)."""

    model: str = "mjolnir-o"
    """Registered model name (kgtool.agents.registry.MODELS)."""
    name: str | None = None
    """Run name: outputs/runs/<name>/vN; default the model name."""
    episodes: int | None = None
    """Total training-episode budget of the run (resumes count towards it); None with no --minutes: 3M."""
    minutes: float | None = None
    """Wall-clock budget of this invocation, in minutes (None: no limit)."""
    workers: int = field(default_factory=default_workers)
    """A3C worker processes."""
    seed: int = 0
    """Master seed; worker k of session s uses a seed derived from (seed, s, k), recorded in the run."""
    envs_per_worker: int | None = None
    """Episodes each worker steps together (one batched forward per step): its rows, with ``refill``; None:
    16, or 8 for a model that runs its own episode loop (SAVN, whose whole batches do not refill)."""
    lr: float | None = None
    """Shared Adam learning rate; None: the model's registry ``default_lr``, else 3e-3 (paper: 1e-4; with 16
    refilled rows per update and a budget of CPU-minutes, 3e-3 decayed linearly; BENCHMARKS.md)."""
    lr_schedule: str = "linear"
    """How the learning rate moves over the run's budget: linear (from lr down to zero at the end of the
    budget: the wall-clock one with --minutes, else the episode one), or constant (the paper's)."""
    amsgrad: bool = True
    """AMSGrad variant of the shared Adam (released code)."""
    gamma: float = 0.99
    """Discount."""
    tau: float = 1.0
    """GAE lambda."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus."""
    value_loss_coef: float = 0.5
    """Weight of the value loss."""
    grad_clip: float = 100.0
    """Gradient-norm clip per update."""
    rollout_steps: int = 10
    """Steps per A3C update. With ``refill`` every row takes this many steps (episodes running at its end
    bootstrap from V(s_T)); without, a batch's episodes of at most max_episode_steps fit in one rollout."""
    refill: bool = True
    """Rows that never idle (kgtool.train.refill): a worker's row whose episode ends starts the next one at
    once, so every step runs envs_per_worker rows; False: each batch of envs_per_worker episodes runs to its
    end and the batch shrinks as they finish (the paper's way). Models without a batched learning pass
    (SAVN) always run whole batches."""
    max_episode_steps: int = 30
    """Step limit of a training episode."""
    hidden_size: int = 512
    """LSTM hidden size."""
    dropout: float | None = None
    """Dropout on the LSTM input; None: the model's own (MJOLNIR-o: 0, as its release, which defines 0.25
    but never applies it; the visual models: 0.25)."""
    prev_action: str = "probs"
    """MJOLNIR-o's previous-action input: "index" (an embedding of the action) or "probs" (the release:
    ReLU(Linear(6 -> 10)) of the previous step's action probabilities)."""
    sequence_learning: bool = True
    """Models that offer it (MJOLNIR-o and its ablations) compute each update's loss in one batched pass
    over the rollout (same loss and gradient; see docs/train.md); False: autograd through the acting steps."""
    partial_reward: bool = True
    """Pay MJOLNIR's partial rewards (False: --no-partial-reward, the plain SAVN reward)."""
    train_adjacency: bool = False
    """Make the normalised adjacency a trainable parameter (what the released code silently did)."""
    graph_unit: str = "relu"
    """The unit of MJOLNIR-o's graph stages: relu (the release's) or leaky (a leaky ReLU, slope 0.01, which
    always passes a gradient); see docs/train.md, "is the graph alive"."""
    target_reward: float = 5.0
    """R_t, paid on Done with the target visible."""
    step_penalty: float = -0.01
    """Step penalty."""
    partial_scale: float = 0.1
    """k in R_p = Pr(t|p) R_t k."""
    rooms: tuple[str, ...] = ("kitchen", "living_room", "bedroom", "bathroom")
    """Room types training cycles over."""
    holdout_targets: tuple[str, ...] = ()
    """Target types no training or validation episode has (``--holdout-targets``): they stay graph nodes,
    in the vocabulary and in the model's inputs, so an evaluation on them alone asks whether the graph
    carries what was learnt to targets never trained on. Kept in vocabulary order."""
    val_episodes_per_room: int = 250
    """Fixed validation episodes per room type (validation floorplans 17-20 of each room)."""
    val_max_steps: int = 100
    """Step limit of a validation episode (living rooms: twice this, as the released evaluation)."""
    val_seed: int = 0
    """Seed of the validation episodes and of the policy's sampling during validation."""
    train_sr_episodes_per_room: int = 0
    """At every validation, also this many episodes per room type on the *training* floorplans
    (``--train-sr-episodes``): a fixed list drawn once, as the validation list is, from a seed derived from
    ``val_seed`` (kgtool.train.validation.train_sr_seed); the SR beside the validation SR shows whether a model
    overfits the floorplans it trains on. 0: off."""
    checkpoint_every: int = 50_000
    """Write a checkpoint (and validate) every this many episodes ..."""
    checkpoint_minutes: float = 5.0
    """... or this many minutes, whichever comes first."""
    keep_checkpoints: int = 3
    """Checkpoints kept besides the best."""
    start_method: str = "fork"
    """torch.multiprocessing start method of the workers: fork or spawn."""
    graph: str | None = None
    """Graph artifact reference (None: latest)."""
    graph_init: str = "default"
    """How MJOLNIR-o's graph embedding (its Linear(V, 512)) starts: default (PyTorch's) or zero, so that the
    graph adds nothing to the LSTM's input until the policy's gradient makes it (docs/train.md)."""
    graph_control: str | None = None
    """Train on a control graph in place of the artifact's (kgtool.graph.controls): rewired (a
    degree-preserving rewiring, seeded by ``graph_control_seed``) or empty (no edge); None: the graph itself.
    Does training with the graph help? Compare with a run on a control (docs/train.md)."""
    graph_control_seed: int = 0
    """Seed of the rewiring of ``--graph-control rewired``."""
    embeddings: str | None = None
    """Embeddings artifact reference (None: latest)."""
    vectors: str = "center"
    """How the word vectors are prepared before the model and the environment see them
    (kgtool.embeddings.transform): raw (as exported; the paper's), center (minus their mean over the node
    types), standardize, or pca:K (centred and projected on K principal directions). Default center, chosen on
    the validation floorplans (BENCHMARKS.md, "which property of the vectors")."""
    scenes: str | None = None
    """Scenes artifact reference (None: latest)."""

    def __post_init__(self) -> None:
        if self.envs_per_worker is None:
            object.__setattr__(self, "envs_per_worker", default_envs_per_worker(self.model))
        if self.episodes is not None and self.episodes <= 0:
            raise KgtoolError(f"--episodes must be > 0 (got {self.episodes})")
        if self.minutes is not None and not self.minutes > 0:
            raise KgtoolError(f"--minutes must be > 0 (got {self.minutes})")
        for name in ("workers", "envs_per_worker", "rollout_steps", "max_episode_steps", "hidden_size",
                     "checkpoint_every", "keep_checkpoints"):
            if getattr(self, name) <= 0:
                raise KgtoolError(f"{name.replace('_', '-')} must be > 0 (got {getattr(self, name)})")
        if self.val_episodes_per_room < 0 or self.val_max_steps <= 0:
            raise KgtoolError("validation episodes must be >= 0 and the validation step limit > 0")
        object.__setattr__(self, "train_sr_episodes_per_room",
                           whole_count(option_flag("train_sr_episodes_per_room"), self.train_sr_episodes_per_room))
        if self.lr is None:  # the model's own default (chosen on validation floorplans, BENCHMARKS.md)
            object.__setattr__(self, "lr", default_lr(self.model))
        if not self.lr > 0:
            raise KgtoolError(f"--lr must be > 0 (got {self.lr})")
        if self.start_method not in ("fork", "spawn"):
            raise KgtoolError(f"start method must be fork or spawn, not {self.start_method!r}")
        if not self.rooms:
            raise KgtoolError("no room types to train on")
        if self.prev_action not in ("index", "probs"):
            raise KgtoolError(f"--prev-action must be index or probs, not {self.prev_action!r}")
        if (self.graph_unit, self.graph_init) != ("relu", "default"):  # the defaults need no torch to check
            from kgtool.agents.mjolnir import GRAPH_INITS, GRAPH_UNITS  # lazy: torch

            if self.graph_unit not in GRAPH_UNITS:
                raise KgtoolError(f"--graph-unit must be {', '.join(GRAPH_UNITS[:-1])} or {GRAPH_UNITS[-1]}, "
                                  f"not {self.graph_unit!r}")
            if self.graph_init not in GRAPH_INITS:
                raise KgtoolError(f"--graph-init must be {' or '.join(GRAPH_INITS)}, not {self.graph_init!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise KgtoolError(f"--lr-schedule must be {' or '.join(LR_SCHEDULES)}, not {self.lr_schedule!r}")
        if self.dropout is not None and not 0.0 <= self.dropout < 1.0:
            raise KgtoolError(f"--dropout must be in [0, 1) (got {self.dropout})")
        object.__setattr__(self, "holdout_targets", check_holdout_targets(self.holdout_targets, self.rooms))
        if self.graph_control is not None and self.graph_control not in GRAPH_CONTROLS:
            raise KgtoolError(f"--graph-control must be {' or '.join(GRAPH_CONTROLS)}, not {self.graph_control!r}")
        object.__setattr__(self, "graph_control_seed",
                           whole_count(option_flag("graph_control_seed"), self.graph_control_seed))
        object.__setattr__(self, "vectors", parse_vector_mode(self.vectors))

    @property
    def run_name(self) -> str:
        return self.name or self.model

    @property
    def episode_budget(self) -> int | None:
        """Total episodes to reach (None: only the minutes budget stops the run)."""
        if self.episodes is None and self.minutes is None:
            return PAPER_EPISODES
        return self.episodes

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain data; fields added since runs were first recorded are left out at their
        default (:data:`ADDED_FIELDS`), so an earlier run's parameters, and so its fingerprint, stay the same."""
        d = asdict(self)
        for name, default in ADDED_FIELDS.items():
            if d.get(name) == default:
                del d[name]
        d["rooms"] = list(self.rooms)
        if "holdout_targets" in d:
            d["holdout_targets"] = list(self.holdout_targets)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        """The config of a recorded run; a field it lacks (added since) takes the value that behaves as before."""
        known = {f.name for f in fields(cls)}
        kw = {**ADDED_FIELDS, **{k: v for k, v in d.items() if k in known}}
        for name in ("rooms", "holdout_targets"):
            if name in kw:
                kw[name] = tuple(kw[name])
        return cls(**kw)

    def fingerprint_params(self) -> dict[str, Any]:
        """The parameters that define the result (budgets of one invocation and the worker count included)."""
        return self.to_dict()

    def with_(self, **changes: Any) -> "TrainConfig":
        return replace(self, **changes)


LR_SCHEDULES: tuple[str, ...] = ("constant", "linear")
ADDED_FIELDS: dict[str, Any] = {"lr_schedule": "constant", "refill": False, "holdout_targets": (),
                                "train_sr_episodes_per_room": 0, "vectors": "raw", "graph_unit": "relu",
                                "graph_init": "default", "graph_control": None, "graph_control_seed": 0}
"""Fields added after runs were first recorded, with the default that behaves as before they existed."""


def whole_count(flag: str, value: Any) -> int:
    """``value`` as a whole number >= 0, else one KgtoolError naming ``flag``."""
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise KgtoolError(f"{flag} must be a whole number >= 0 (got {value!r})")
    return value


def check_holdout_targets(names: Sequence[str], rooms: Sequence[str]) -> tuple[str, ...]:
    """The held-out target types in vocabulary order, or one KgtoolError: a type outside the vocabulary, a
    type that is no room's target, or every target of a trained room (of ``rooms``) held out. A split name
    (kgtool.vocab.TARGET_SPLITS: ``ssnet-18-4``, ``ssnet-14-8``) stands for its types."""
    names = expand_target_splits(names)
    if not names:
        return ()
    flag = "--holdout-targets"
    unknown = [t for t in names if t not in DEFAULT_VOCABULARY]
    if unknown:
        raise KgtoolError(f"{flag}: unknown type {', '.join(map(repr, unknown))} (not in the vocabulary)")
    targets = {t for room in DEFAULT_ROOMS.values() for t in room.targets}
    no_target = [t for t in names if t not in targets]
    if no_target:
        raise KgtoolError(f"{flag}: {', '.join(no_target)} {'is' if len(no_target) == 1 else 'are'} not a target "
                          f"of any room ({', '.join(DEFAULT_ROOMS)})")
    held = set(names)
    for name in rooms:
        try:
            room = room_by_name(name)
        except KgtoolError:
            continue  # an unknown room is reported where the rooms are resolved
        if set(room.targets) <= held:
            raise KgtoolError(f"{flag}: every target of {room.name} would be held out "
                              f"({', '.join(room.targets)}); keep at least one to train on")
    return tuple(t for t in DEFAULT_VOCABULARY.types if t in held)


def lr_scale(schedule: str, progress: float) -> float:
    """The factor on the base learning rate at ``progress`` (0 at the start of the budget, 1 at its end)."""
    if schedule == "linear":
        return max(0.0, 1.0 - min(1.0, max(0.0, progress)))
    return 1.0


PRESETS: dict[str, dict[str, Any]] = {
    "kgtool": {},
    "paper": {"lr": 1e-4, "envs_per_worker": 1, "prev_action": "probs", "dropout": 0.0, "train_adjacency": True,
              "graph_unit": "relu", "graph_init": "default",
              "val_episodes_per_room": 25, "checkpoint_every": 5000, "refill": False, "rollout_steps": 50,
              "lr_schedule": "constant", "vectors": "raw"},
}
"""Named settings ``kgtool train --preset`` starts from (options given beside it win). ``kgtool``: the
defaults above, chosen on the validation floorplans for a budget of CPU-hours (BENCHMARKS.md, "time to
quality"). ``paper``: the paper's hyper-parameters with the released code's forward pass (lr 1e-4, one
episode per update per worker, the previous step's action probabilities as input, no dropout applied, the
normalised adjacency trained as the release silently did)."""


def preset_config(preset: str = "kgtool", **fields_given: Any) -> TrainConfig:
    """A TrainConfig from a preset of :data:`PRESETS`, with ``fields_given`` on top."""
    if preset not in PRESETS:
        raise KgtoolError(f"unknown preset {preset!r}; use {' or '.join(PRESETS)}")
    return TrainConfig(**{**PRESETS[preset], **fields_given})


RESUME_CHANGEABLE: frozenset[str] = frozenset({
    "episodes", "minutes", "workers", "envs_per_worker", "lr", "lr_schedule", "checkpoint_every", "checkpoint_minutes",
    "val_episodes_per_room", "train_sr_episodes_per_room", "start_method",
})
"""The TrainConfig fields a resumed run may change (budgets, parallelism, learning rate, checkpointing, the
number of validation episodes); every other field defines the run, and giving it on resume is refused."""

_FLAGS = {"val_episodes_per_room": "--val-episodes", "train_sr_episodes_per_room": "--train-sr-episodes",
          "partial_reward": "--no-partial-reward"}


def option_flag(field_name: str) -> str:
    """The command-line flag of a TrainConfig field (``lr`` -> ``--lr``)."""
    return _FLAGS.get(field_name, "--" + field_name.replace("_", "-"))


def refuse_fixed_on_resume(ref: str, overrides: Mapping[str, Any], *, features: str | None = None,
                           force: bool = False) -> None:
    """Raise one KgtoolError naming every option given with ``--resume`` that cannot change mid-run.

    ``overrides``: the TrainConfig fields given (None = not given); ``features`` / ``force``: the train
    stage's other options, which a resumed run cannot take either (it keeps its features artifact).
    """
    names = [f.name for f in fields(TrainConfig)]
    fixed = [option_flag(n) for n in names if overrides.get(n) is not None and n not in RESUME_CHANGEABLE]
    fixed += sorted(k for k in overrides if k not in names)
    fixed += [flag for flag, given in (("--features", features is not None), ("--force", force)) if given]
    if fixed:
        changeable = ", ".join(option_flag(n) for n in names if n in RESUME_CHANGEABLE)
        raise KgtoolError(f"{ref}: {', '.join(fixed)} cannot be given with --resume (a resumed run keeps "
                          f"its own); changeable on resume: {changeable}")


CLI_FIELDS: tuple[str, ...] = (
    "episodes", "minutes", "name", "graph", "embeddings", "scenes", "lr", "lr_schedule", "envs_per_worker",
    "rollout_steps", "checkpoint_every", "checkpoint_minutes", "val_episodes_per_room", "train_sr_episodes_per_room",
    "dropout", "prev_action", "vectors", "start_method", "rooms", "holdout_targets", "partial_reward",
    "train_adjacency", "graph_unit", "graph_init", "graph_control", "graph_control_seed")
"""The TrainConfig fields ``kgtool train`` takes as options (beyond model, seed and workers, always written)."""


def _flag_value(value: Any) -> str:
    if isinstance(value, (tuple, list)):
        return ",".join(str(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def train_command(cfg: TrainConfig, features: str | None = None) -> str:
    """The ``kgtool train`` line that trains ``cfg`` again: model, seed and workers always, then each option
    whose value differs from the preset it starts from (``--preset paper`` where that leaves fewer to write),
    ``--features`` where given; a field no option sets that still differs is named after it (``# also: ...``)."""
    def differing(preset: str) -> list[str]:
        base = preset_config(preset, model=cfg.model)
        return [f.name for f in fields(cfg) if f.name not in ("model", "seed", "workers")
                and getattr(cfg, f.name) != getattr(base, f.name)]

    preset = min(PRESETS, key=lambda p: (len(differing(p)), p != "kgtool"))
    parts = ["kgtool train", *(["--preset", preset] if preset != "kgtool" else []), "--model", cfg.model,
             "--seed", str(cfg.seed), "--workers", str(cfg.workers)]
    no_option = []
    for name in differing(preset):
        value = getattr(cfg, name)
        if name == "partial_reward" and value is False:
            parts.append("--no-partial-reward")
        elif name == "train_adjacency" and value is True:
            parts.append("--train-adjacency")
        elif name in CLI_FIELDS and value is not None and not isinstance(value, bool):
            parts += [option_flag(name), _flag_value(value)]
        else:
            no_option.append(f"{name}={_flag_value(value)}")
    if features:
        parts += ["--features", features]
    return " ".join(parts) + (f"   # also: {', '.join(no_option)}" if no_option else "")
