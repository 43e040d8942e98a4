"""The configuration of one training run (written whole into the run's config.json and manifest)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping, Sequence

from kgtool.cores import available_cores
from kgtool.embeddings.transform import parse_vector_mode
from kgtool.errors import KgtoolError
from kgtool.graph.controls import CONTROLS as GRAPH_CONTROLS
from kgtool.train.options import added_fields, flags, option, options, resume_changeable, run_checks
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


def check_node_size(value: Any) -> int:
    """``--node-size``: a whole number > 0 that the attention heads of mjolnir-zs divide (4)."""
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0 or value % 4:
        raise KgtoolError(f"--node-size must be a whole number > 0 and a multiple of 4 (got {value!r})")
    return value


def check_node_input(value: Any) -> str:
    """``--node-input``: one of mjolnir-zs's inputs to its graph convolutions (kgtool.agents.zeroshot.NODE_INPUTS)."""
    from kgtool.agents.zeroshot import NODE_INPUTS  # lazy: torch

    if value not in NODE_INPUTS:
        raise KgtoolError(f"--node-input must be {' or '.join(NODE_INPUTS)}, not {value!r}")
    return str(value)


def check_attention_query(value: Any) -> str:
    """``--attention-query``: one of mjolnir-zs's attention queries (kgtool.agents.zeroshot.QUERIES)."""
    from kgtool.agents.zeroshot import QUERIES  # lazy: torch

    if value not in QUERIES:
        raise KgtoolError(f"--attention-query must be {' or '.join(QUERIES)}, not {value!r}")
    return str(value)


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run.

    Defaults are the paper's (Appendix D, released code) except where a budget of CPU-hours asks otherwise,
    chosen on the validation floorplans with ``benchmarks/time_to_quality.py`` (BENCHMARKS.md, "time to
    quality"): the learning rate, episodes per update, validation size and checkpoint interval. The paper's
    own values are ``--preset paper`` (:data:`PRESETS`)."""

    model: str = option(
        "mjolnir-o", help="Registered model: {models} (default {default}).",
        doc="a registered model: `mjolnir-o`, `mjolnir-o-no-g`, `mjolnir-o-w`, `mjolnir-zs` (zero-shot, below), "
            "`random` (+ the visual models when registered; kgtool.agents.registry)")
    name: str | None = option(
        None, help="Run name (default: the model name).", doc="run name: outputs/runs/NAME/vN",
        doc_default="the model name")
    episodes: int | None = option(
        None, help=f"Total training episodes of the run (default {PAPER_EPISODES:,} when no --minutes).",
        doc="total training episodes of the run (a resumed run counts what it already trained)", metavar="N",
        doc_default="3,000,000 when no `--minutes`", resume=True)
    minutes: float | None = option(
        None, help="Wall-clock budget of this invocation.", doc="wall-clock budget of this invocation, in minutes",
        metavar="M", resume=True)
    workers: int = option(
        default_factory=default_workers, help="A3C worker processes (default: cores).", doc="A3C worker processes",
        metavar="N", doc_default="the machine's cores", resume=True)
    seed: int = option(
        0, help="Master seed (default {default}).", metavar="S",
        doc="master seed; worker k of session s gets `SeedSequence([S, s]).generate_state(N)[k]`, recorded in the "
            "manifest")
    envs_per_worker: int | None = option(
        None, help="Episodes stepped together per worker (default 16; SAVN 8).",
        doc="episodes each worker steps together, one batched forward per step (its rows, with `--refill`); "
            "8 for a model that runs its own episode loop (SAVN, whose whole batches do not refill)",
        doc_default="16 (SAVN 8)", resume=True)
    lr: float | None = option(
        None, help=f"Learning rate (default: the model's own, chosen on validation floorplans, else {DEFAULT_LR:g}; "
                   "the paper's 1e-4 is --preset paper).",
        doc="shared Adam learning rate (the paper's 1e-4 is `--preset paper`; kgtool's 3e-3 goes with 16 refilled "
            "rows per update and a linear decay); see \"Short budgets\"; visual models' own defaults: docs/vision.md",
        doc_default="the model's `default_lr`, else 3e-3", resume=True)
    lr_schedule: str = option(
        "linear", help="constant or linear (from --lr to zero at the end of the budget: --minutes, else --episodes; "
                       "default {default}).",
        doc="`linear`, from `--lr` down to zero at the end of the run's budget (its wall clock with `--minutes`, "
            "counting earlier sessions of a resumed run; else its `--episodes`), or `constant` (the paper's, "
            "`--preset paper`); the rate of the moment is the TensorBoard scalar `train/lr`",
        resume=True, before="constant")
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
    rollout_steps: int = option(
        10, help="Steps per update (default {default}).",
        doc="steps per A3C update: with `--refill` every row takes this many (episodes running at its end "
            "bootstrap from V(s_T)); without, a batch's episodes of at most 30 steps fit in one rollout; see "
            "\"Rows that never idle\"")
    refill: bool = option(
        True, kind="toggle", flag="--refill", before=False,
        help="A row whose episode ends starts the next one at once (default); --no-refill: each batch of episodes "
             "runs to its end.",
        doc="rows that never idle (kgtool.train.refill): a row whose episode ends starts the next one at once, so "
            "every step runs `--envs-per-worker` rows; `--no-refill`: each batch of episodes runs to its end and "
            "shrinks as they finish (the paper's way; `--preset paper`); models without a batched learning pass "
            "(SAVN) always run whole batches")
    max_episode_steps: int = 30
    """Step limit of a training episode."""
    hidden_size: int = 512
    """LSTM hidden size."""
    dropout: float | None = option(
        None, model_input=True,
        help="Dropout on the LSTM input (default: the model's own; MJOLNIR-o 0 as its release, the visual "
             "models 0.25).",
        doc="dropout on the LSTM input, in [0, 1): MJOLNIR-o 0 (its release defines 0.25 but never applies it), "
            "the visual models 0.25", doc_default="the model's")
    prev_action: str = option(
        "probs", model_input=True,
        help="MJOLNIR-o's previous-action input: index or probs (the release's; default {default}).",
        doc="MJOLNIR-o's previous-action input: `probs` (the release's: ReLU(Linear(6 -> 10)) of the previous "
            "step's action probabilities) or `index` (an embedding of the action)")
    sequence_learning: bool = True
    """Models that offer it (MJOLNIR-o and its ablations) compute each update's loss in one batched pass
    over the rollout (same loss and gradient; see docs/train.md); False: autograd through the acting steps."""
    partial_reward: bool = option(
        True, kind="off", flag="--no-partial-reward",
        help="Train without MJOLNIR's partial rewards (the plain SAVN reward).",
        doc="plain SAVN reward (R_t on success, the step penalty otherwise) for any model, in place of MJOLNIR's "
            "partial rewards")
    train_adjacency: bool = option(
        False, kind="on", model_input=True, help="Train the normalised adjacency (the released code did, silently).",
        doc="make the normalised adjacency a trainable parameter (the released code did this silently)")
    graph_unit: str = option(
        "relu", model_input=True, before="relu",
        help="The unit of MJOLNIR-o's graph stages: relu (the release's), leaky or norm (default {default}).",
        doc="the unit of MJOLNIR-o's graph stages: `relu` (the release's), `leaky` (slope 0.01, always passes a "
            "gradient) or `norm` (the narrow stages' pre-activations standardised per state over their nodes and "
            "units, then ReLU); see \"Is the graph alive\"")
    target_reward: float = 5.0
    """R_t, paid on Done with the target visible."""
    step_penalty: float = -0.01
    """Step penalty."""
    partial_scale: float = 0.1
    """k in R_p = Pr(t|p) R_t k."""
    rooms: tuple[str, ...] = option(
        ("kitchen", "living_room", "bedroom", "bathroom"), kind="list",
        help="Comma-separated room types to train on, of {rooms} (default: all; rooms the scene set lacks are "
             "skipped).",
        doc="comma-separated room types training cycles over; rooms the scene set lacks are skipped",
        doc_default="all four")
    holdout_targets: tuple[str, ...] = option(
        (), kind="list", metavar="LIST", before=(),
        help="Comma-separated target types no training or validation episode has, e.g. Mug,CD,Towel,Vase, or a "
             "named split: ssnet-18-4, ssnet-14-8 (they stay in the graph and the vocabulary; evaluate on them "
             "with kgtool episodes --targets).",
        doc="comma-separated target types no training and no validation episode has (e.g. `Mug,CD,Towel,Vase`), "
            "or a named split `ssnet-18-4` / `ssnet-14-8` (\"Held-out targets and named splits\"); they stay "
            "graph nodes, in the vocabulary and in the model's inputs, so `kgtool episodes --targets LIST` + "
            "`kgtool eval` measure them never trained on. Recorded in vocabulary order in the run's `params` and "
            "manifest. One line, exit 2, no run folder: an unknown type, a type that is no room's target, every "
            "target of a trained room held out (named), or no training floorplan with a target left")
    val_episodes_per_room: int = option(
        250, flag="--val-episodes", help="Validation episodes per room type (default {default}).",
        doc="fixed validation episodes per room type, on validation floorplans 17-20 of each room (1,000 in all: "
            "a 95 % interval of about +-3 SR points)", resume=True)
    val_max_steps: int = 100
    """Step limit of a validation episode (living rooms: twice this, as the released evaluation)."""
    val_seed: int = 0
    """Seed of the validation episodes and of the policy's sampling during validation."""
    train_sr_episodes_per_room: int = option(
        0, flag="--train-sr-episodes", metavar="N", resume=True, before=0,
        help="At every validation also N episodes per room type on the training floorplans (a fixed list), their "
             "SR beside the validation SR in validation.csv and the eval report's convergence figure (default 0: "
             "off).",
        doc="at every validation also N episodes per room type on the **training** floorplans (a fixed list drawn "
            "once from a seed derived from the validation seed), their SR in `validation.csv` beside the "
            "validation SR: the eval report's convergence figure. A whole number >= 0 (else one line, exit 2, "
            "nothing written); `--preset paper` leaves it off, `kgtool pipeline --budget repro` sets it to 250",
        doc_default="0 (off)")
    checkpoint_every: int = option(
        50_000, help="Episodes between checkpoints + validation (default {default}).",
        doc="episodes between checkpoints (and validations)", doc_default="50,000", resume=True)
    checkpoint_minutes: float = option(
        5.0, help="... or minutes (default {default}).", doc="... or minutes, whichever comes first",
        doc_default="5", resume=True)
    keep_checkpoints: int = 3
    """Checkpoints kept besides the best."""
    start_method: str = option(
        "fork", help="Worker start method: fork or spawn (default {default}).",
        doc="torch.multiprocessing start method of the workers: `fork` or `spawn` (both tested)", resume=True)
    graph: str | None = option(
        None, help="Graph artifact (default: latest).",
        doc="graph artifact reference (`name`, `name/vN`, a folder)", doc_default="latest")
    graph_init: str = option(
        "default", model_input=True, before="default",
        help="How MJOLNIR-o's graph embedding starts: default or zero (it adds nothing until training makes it; "
             "default {default}).",
        doc="how MJOLNIR-o's graph embedding (its `Linear(V, 512)`) starts: `default` (PyTorch's) or `zero` "
            "(weights and bias 0: the graph adds nothing to the LSTM's input until the policy's gradient grows it)")
    graph_control: str | None = option(
        None, before=None, metavar="rewired|empty",
        help="Train on a control graph in place of --graph's: rewired (degree-preserving, seeded by "
             "--graph-control-seed) or empty (no edge).",
        doc="train on a control graph in place of `--graph`'s (kgtool.graph.controls): a degree-preserving "
            "rewiring (seeded) or no edge; the nodes, word vectors and partial rewards stay. Recorded in the "
            "run's parameters and checkpoints (whose `model_inputs` hold the graph trained on); the inputs line "
            "says `graph graph/default/v1 (rewired, seed 0)`. Does training with the graph help? Compare with a "
            "run on a control")
    graph_control_seed: int = option(
        0, before=0, metavar="S", help="Seed of the rewiring (default {default}).",
        doc="seed of the rewiring of `--graph-control rewired`, a whole number >= 0")
    embeddings: str | None = option(
        None, help="Embeddings artifact (default: latest).", doc="embeddings artifact reference",
        doc_default="latest")
    vectors: str = option(
        "center", before="raw",
        help="How the word vectors are prepared: raw (as exported, the paper's), center, standardize, or pca:K "
             "(K principal directions; a 300-d table at a 50-d cost) (default {default}).",
        doc="how the word vectors are prepared before the model and the environment's cosines see them "
            "(kgtool.embeddings.transform): `raw` (as exported; the paper's, `--preset paper`), `center` (minus "
            "their mean over the node types), `standardize` (centred, each dimension divided by its spread), "
            "`pca:K` (centred and projected on K principal directions: a 300-d table at a 50-d table's cost); "
            "anything else is one line, exit 2. Default chosen on the validation floorplans; see \"Word vectors\"")
    node_size: int = option(
        64, before=64, model_input=True, metavar="N", check=check_node_size,
        help="mjolnir-zs: width of the per-node features, a multiple of 4 (default {default}).",
        doc="width of mjolnir-zs's per-node features (kgtool.agents.zeroshot), a multiple of its 4 attention "
            "heads; read by mjolnir-zs only (MJOLNIR-o and its ablations refuse it)")
    node_input: str = option(
        "words", before="words", model_input=True, metavar="WHAT", check=check_node_input,
        help="mjolnir-zs: what its graph convolutions read at each node: words (the node's projected word "
             "vector and whether it is visible) or context (the node's context row: visible, box, cosine to the "
             "target) (default {default}).",
        doc="what mjolnir-zs's graph convolutions read at each node (kgtool.agents.zeroshot): `words` (whether "
            "the node is visible and its projected word vector: each node knows its type) or `context` (the "
            "node's context row, whether visible, its box and its word vector's cosine to the target: nothing "
            "that names the type); read by mjolnir-zs only")
    attention_query: str = option(
        "target", before="target", model_input=True, metavar="WHAT", check=check_attention_query,
        help="mjolnir-zs: the query of its attention over the nodes: target (from the target's word vector) or "
             "learned (one learnt vector for every target) (default {default}).",
        doc="the query of mjolnir-zs's attention over the nodes (kgtool.agents.zeroshot): `target` (a linear map "
            "of the target's word vector) or `learned` (one learnt vector per head, the same for every target, so "
            "that the target is singled out only by its node's features); read by mjolnir-zs only")
    target_row: bool = option(
        False, before=False, model_input=True, kind="on",
        help="mjolnir-zs: its LSTM also reads the target's own context row (whether in view, its box).",
        doc="mjolnir-zs's LSTM also reads the target's own context row (whether it is in view, its box, its "
            "cosine), beside the pooled nodes, so that stopping has an input that means the same for every "
            "target; read by mjolnir-zs only")
    node_cosine: bool = option(
        True, before=True, model_input=True, kind="off", flag="--no-node-cosine",
        help="mjolnir-zs: the per-node features leave out each node's cosine to the target (the target's own "
             "row keeps it).",
        doc="mjolnir-zs's per-node features without the column of each node's word-vector cosine to the target "
            "(kgtool.agents.zeroshot), so that only the graph relates a node to the target; the target's own row "
            "(`--target-row`) keeps it; read by mjolnir-zs only")
    scenes: str | None = option(
        None, help="Scene set artifact (default: latest).", doc="scene set artifact reference; M is the latest "
        "`m/<room>` of each room", doc_default="latest")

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
        assert self.lr is not None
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
        run_checks(self)  # the checks declared with the options (kgtool.train.options)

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


LR_SCHEDULES: tuple[str, ...] = ("constant", "linear")
ADDED_FIELDS: dict[str, Any] = added_fields(TrainConfig)
"""Fields added after runs were first recorded, with the value that behaves as before they existed (each
option's ``before``)."""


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


RESUME_CHANGEABLE: frozenset[str] = resume_changeable(TrainConfig)
"""The TrainConfig fields a resumed run may change (budgets, parallelism, learning rate, checkpointing, the
number of validation episodes: each option's ``resume``); every other field defines the run, and giving it on
resume is refused."""
_FLAGS = flags(TrainConfig)


def option_flag(field_name: str) -> str:
    """The command-line flag of a TrainConfig field (``lr`` -> ``--lr``; a field that is no option: the same
    rule)."""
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


CLI_FIELDS: tuple[str, ...] = tuple(f.name for f, spec in options(TrainConfig)
                                    if f.name not in ("model", "seed", "workers"))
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
    kinds = {f.name: spec.kind for f, spec in options(TrainConfig)}
    for name in differing(preset):
        value, kind = getattr(cfg, name), kinds.get(name)
        if (kind == "off" and value is False) or (kind == "on" and value is True):
            parts.append(option_flag(name))
        elif kind == "toggle":
            parts.append(option_flag(name) if value else "--no-" + option_flag(name)[2:])
        elif kind in ("value", "list") and value is not None:
            parts += [option_flag(name), _flag_value(value)]
        else:
            no_option.append(f"{name}={_flag_value(value)}")
    if features:
        parts += ["--features", features]
    return " ".join(parts) + (f"   # also: {', '.join(no_option)}" if no_option else "")
