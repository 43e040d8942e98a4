"""The configuration of the ``eval`` and ``episodes`` stages: the one place their options are named, defaulted
and validated (the CLI takes its defaults from here)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Sequence

from kgtool.errors import KgtoolError
from kgtool.vocab import expand_target_splits

STOP_RULES: tuple[str, ...] = ("sampled", "sampled+env")
REPORT_FORMATS: tuple[str, ...] = ("md", "html")


def check_stop_rules(stop: Sequence[str]) -> None:
    """KgtoolError unless ``stop`` is one or more distinct stopping rules of :data:`STOP_RULES`."""
    bad = [s for s in stop if s not in STOP_RULES]
    if bad or not stop:
        raise KgtoolError(f"unknown stopping rule {', '.join(bad) or '(none)'}; use {' or '.join(STOP_RULES)}")
    if len(set(stop)) != len(stop):
        raise KgtoolError("a stopping rule is given twice")


def check_report_format(report: str) -> None:
    """KgtoolError unless ``report`` is one of :data:`REPORT_FORMATS`."""
    if report not in REPORT_FORMATS:
        raise KgtoolError(f"unknown report format {report!r}; use {' or '.join(REPORT_FORMATS)}")


@dataclass(frozen=True)
class EvalConfig:
    """Parameters of the ``eval`` stage (written whole into the manifest, except ``workers``)."""

    runs: tuple[str, ...] = ()  # run artifact references (``mjolnir-o``, ``runs/mjolnir-o/v2``, a folder)
    random: bool = False  # also evaluate the Random baseline (uniform over the six actions)
    checkpoint: str = "best"  # which checkpoint of each run: "best" (on validation), "last", or a file path
    episodes: str | None = None  # episodes artifact reference; None = episodes/default (drawn if missing)
    scenes: str | None = None  # scenes artifact; None = the one the episode list was drawn from
    stop: tuple[str, ...] = ("sampled",)  # stopping rules; the first one fills Tables 1 and 2
    seeds: int = 1  # evaluation seeds 0..seeds-1 (the policy samples, so results vary with the seed)
    seed: int = 0  # offset added to every evaluation seed
    max_steps: int = 100  # step limit of an episode
    max_steps_living_room: int = 200  # step limit in living rooms (SAVN / MJOLNIR)
    report: str = "md"  # report format: md or html (report.md is always written)
    bootstrap: int = 2000  # bootstrap resamples of the 95 % intervals
    trajectory_maps: int = 3  # top-down maps of this many successful and this many failed episodes
    name: str = "default"  # eval artifact name
    workers: int = 0  # processes; 0 = every core available (not part of the fingerprint)
    graph_controls: bool = False  # also each run with a graph under a rewired and an empty graph
    graph_control_seed: int = 0  # seed of the degree-preserving rewiring (kgtool.evaluate.graph_controls)

    def __post_init__(self) -> None:
        check_report_format(self.report)
        check_stop_rules(self.stop)
        if self.seeds < 1:
            raise KgtoolError(f"--seeds must be at least 1, got {self.seeds}")
        if self.max_steps < 1 or self.max_steps_living_room < 1:
            raise KgtoolError("step limits must be at least 1")
        if self.workers < 0:
            raise KgtoolError(f"--workers must be 0 (all cores) or more, got {self.workers}")
        if self.graph_control_seed < 0:
            raise KgtoolError(f"--graph-control-seed must be 0 or more, got {self.graph_control_seed}")

    def fingerprint_params(self) -> dict[str, Any]:
        """The parameters that define the result: every field but ``workers``; the graph-control fields only
        when the controls are on, so an evaluation made before they existed keeps its fingerprint."""
        params = asdict(self)
        params.pop("workers")
        if not self.graph_controls:
            params.pop("graph_controls")
            params.pop("graph_control_seed")
        return params


@dataclass(frozen=True)
class EpisodesConfig:
    """Parameters of the ``episodes`` stage (written whole into the manifest)."""

    per_room: int = 250  # episodes drawn per room type (the paper: 250, 1000 in all)
    seed: int = 0  # seed of the draw (floorplan, target, start state)
    rooms: tuple[str, ...] = ("kitchen", "living_room", "bedroom", "bathroom")  # room types, in this order
    floorplans: tuple[int, ...] | None = None  # floorplans to draw from; None = each room's test split (21-30)
    targets: tuple[str, ...] | None = None  # only episodes of these target types (rooms with none are skipped);
    # a split name (kgtool.vocab.TARGET_SPLITS, e.g. ssnet-18-4) stands for its held-out types
    name: str = "default"  # artifact name
    scenes: str | None = None  # scenes artifact reference; None = the latest scenes artifact

    def __post_init__(self) -> None:
        if self.targets is not None:
            object.__setattr__(self, "targets", expand_target_splits(self.targets))
