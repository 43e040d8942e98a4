"""The build-graph stage's configuration: the one place its options are named, defaulted, documented and checked."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from kgtool.errors import KgtoolError


@dataclass(frozen=True)
class GraphConfig:
    """Everything ``build-graph`` needs; written whole into the manifest."""

    relationships: Path | None = None
    """VG relationships.json / .json.gz / .json.zip; None: ./data/vg/relationships.json[.gz|.zip], else the
    bundled demo corpus."""
    objects: Path | None = None
    """Optional VG objects.json[.gz|.zip]: adds per-name object counts to mapping.csv (read only if given)."""
    object_aliases: Path | None = None
    """VG object_alias.txt; None: ./data/vg/object_alias.txt, the demo aliases for the demo corpus, else none."""
    predicate_aliases: Path | None = None
    """VG relationship_alias.txt (= predicate_alias.txt); None: looked up like object_aliases."""
    vocab: Path | None = None
    """Vocabulary file (.txt / .json); None: MJOLNIR's 101 types in MJOLNIR's node order."""
    mapping_overrides: Path | None = None
    """Overrides file forcing / forbidding name -> type matches (format in kgtool.graph.names.Overrides)."""
    predicates: tuple[str, ...] = ()
    """Only count these canonical predicates (after normalisation and aliasing); empty: all predicates."""
    threshold: int = 5
    """An edge exists where the weighted count (summed over predicates) is >= threshold (MJOLNIR: 5)."""
    symmetric: bool = False
    """Symmetrise: counts of a->b and b->a are added before thresholding (the diagonal is not doubled)."""
    self_loops: bool = True
    """Keep self-loops (a type related to itself, "plate on plate"); False zeroes the diagonal."""
    fuzzy: bool = False
    """Also try a fuzzy spelling match for names no other rule matched (off by default)."""
    head_nouns: bool = False
    """Also match multi-word names by their trailing words ("coffee mug" -> Mug; off by default)."""
    reference: Path | None = None
    """Reference adjacency (.npy / .csv, same node order) to compare the binary graph with."""
    adjacency: Path | None = None
    """A released adjacency (.npy / .csv in the vocabulary's node order, e.g. MJOLNIR's adjmat.npy) that
    becomes the graph instead of counting VG relationships; any non-zero entry is an edge."""
    adjacency_weighted: Path | None = None
    """With ``adjacency``: the relationship counts behind it (e.g. MJOLNIR's adjmat_w.npy), what
    mjolnir-o-w reads; default: the binary adjacency."""
    from_scenes: str | None = None
    """A scenes artifact (``builtin``, ``alfred``, a version folder) whose layouts become the graph instead of
    VG relationships (kgtool.graph.from_scenes): an edge joins two types related (near, one on the other, or on
    one receptacle) in at least ``threshold`` floorplans of ``scene_split``."""
    scene_split: str = "train"
    """With ``from_scenes``: the floorplans that count (train: every room's first 20; rl-train, val, test,
    all)."""
    radius: float = 1.0
    """With ``from_scenes``: "near" is a 3-D distance between centres of at most this many metres."""
    name: str = "default"
    """Artifact name: the version lands in <out>/graph/<name>/vN/."""
    data_dir: Path = Path("data/vg")
    """Where the default inputs are looked for before falling back to the bundled demo corpus."""

    def __post_init__(self) -> None:
        if not isinstance(self.threshold, int) or self.threshold < 1:
            raise KgtoolError(f"--threshold must be an integer >= 1 (got {self.threshold})")
        if self.from_scenes is not None:
            self._check_from_scenes()
        elif (self.scene_split, self.radius) != ("train", 1.0):
            raise KgtoolError("--split and --radius need --from-scenes (the scene set whose layouts are counted)")
        if self.adjacency_weighted is not None and self.adjacency is None:
            raise KgtoolError("--adjacency-weighted needs --adjacency (the binary graph it belongs to)")
        if self.adjacency is not None:
            counting = [flag for flag, given in (
                ("--relationships", self.relationships is not None), ("--objects", self.objects is not None),
                ("--object-aliases", self.object_aliases is not None),
                ("--predicate-aliases", self.predicate_aliases is not None),
                ("--mapping-overrides", self.mapping_overrides is not None), ("--predicates", bool(self.predicates)),
                ("--threshold", self.threshold != 5), ("--symmetric", self.symmetric),
                ("--no-self-loops", not self.self_loops), ("--fuzzy", self.fuzzy), ("--head-nouns", self.head_nouns),
            ) if given]
            if counting:
                raise KgtoolError(f"--adjacency is the graph as it is; {', '.join(counting)} (options of counting "
                                  "VG relationships) cannot be given with it")

    def _check_from_scenes(self) -> None:
        if not self.radius > 0 or self.radius != self.radius or self.radius == float("inf"):
            raise KgtoolError(f"--radius must be a positive number of metres (got {self.radius})")
        if self.scene_split not in SCENE_SPLITS:
            raise KgtoolError(f"--split must be one of {', '.join(SCENE_SPLITS)} (got {self.scene_split!r})")
        others = [flag for flag, given in (
            ("--adjacency", self.adjacency is not None), ("--relationships", self.relationships is not None),
            ("--objects", self.objects is not None), ("--object-aliases", self.object_aliases is not None),
            ("--predicate-aliases", self.predicate_aliases is not None),
            ("--mapping-overrides", self.mapping_overrides is not None), ("--predicates", bool(self.predicates)),
            ("--symmetric", self.symmetric), ("--fuzzy", self.fuzzy), ("--head-nouns", self.head_nouns),
        ) if given]
        if others:
            raise KgtoolError(f"--from-scenes counts a scene set's layouts; {', '.join(others)} (options of "
                              "another graph source) cannot be given with it")


SCENE_SPLITS = ("train", "rl-train", "val", "test", "all")
"""The floorplan splits ``--from-scenes`` may count (kgtool.vocab.RoomType.split)."""
