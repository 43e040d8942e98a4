"""kgtool: knowledge graphs, partial-reward matrices and object-goal navigation agents (MJOLNIR rebuilt)."""

__version__ = "0.1.0"
