"""What the build-graph stage returns, whether it counted VG relationships or imported an adjacency."""

from __future__ import annotations

from dataclasses import dataclass

from kgtool.artifacts import Artifact
from kgtool.graph.inputs import ResolvedInputs


@dataclass
class GraphResult:
    """What a build returns: the artifact version, whether it was reused, and its statistics."""

    artifact: Artifact
    reused: bool
    stats: dict
    inputs: ResolvedInputs
    reference: dict | None = None
