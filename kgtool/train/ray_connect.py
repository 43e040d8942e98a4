"""Joining Ray for ``kgtool train --backend ray``: the backend's options (:class:`RayOptions`, checked when
made), the import check with its install hint, and connecting to (or starting) a Ray instance."""

from __future__ import annotations

import logging
import os
import re
import socket
from dataclasses import dataclass, field

import numpy as np

from kgtool.errors import KgtoolError

INSTALL_HINT = "pip install 'kgtool[ray]'  (or: pip install 'ray>=2.9')"
NAMESPACE = "kgtool"
_ADDRESS = re.compile(r"^(auto|ray://[^\s:/]+:\d+|[^\s:/]+:\d+)$")


@dataclass(frozen=True)
class RayOptions:
    """How ``--backend ray`` runs (everything else is the run's ``TrainConfig``)."""

    address: str | None = None
    """Cluster to join: ``auto`` (the one ``ray start`` started on this machine), ``HOST:PORT`` (its head's GCS
    address) or ``ray://HOST:PORT`` (Ray Client); None: a private Ray instance on this machine (loopback)."""
    max_staleness: int | None = None
    """Drop gradients computed on weights more than this many versions old (None: 2 x workers)."""
    max_restarts: int = 3
    """Restarts Ray gives each worker actor; also how many times a lost parameter server is recreated."""
    num_cpus: int | None = None
    """CPUs of a private local instance (None: the larger of the workers and this machine's cores)."""
    worker_cpus: float = 1.0
    """CPUs reserved per rollout-worker actor (the parameter server reserves none)."""
    push_delay_s: tuple[float, ...] = field(default=())
    """Seconds rollout worker k waits before pushing each gradient (a slow node; for tests and benchmarks)."""

    def __post_init__(self) -> None:
        if self.address is not None and not _ADDRESS.match(self.address):
            raise KgtoolError(f"--address must be auto, HOST:PORT or ray://HOST:PORT (got {self.address!r})")
        if self.max_staleness is not None and self.max_staleness < 0:
            raise KgtoolError(f"--max-staleness must be >= 0 (got {self.max_staleness})")
        if self.max_restarts < 0:
            raise KgtoolError(f"max_restarts must be >= 0 (got {self.max_restarts})")
        if self.num_cpus is not None and self.num_cpus <= 0:
            raise KgtoolError(f"num_cpus must be > 0 (got {self.num_cpus})")
        if not self.worker_cpus > 0:
            raise KgtoolError(f"worker_cpus must be > 0 (got {self.worker_cpus})")

    def staleness_limit(self, workers: int) -> int:
        return 2 * int(workers) if self.max_staleness is None else int(self.max_staleness)


def require_ray():
    """The ``ray`` module, or one clear error saying how to install it."""
    try:
        import ray  # lazy: ray
    except ImportError:
        raise KgtoolError(f"--backend ray needs Ray, which is not installed: {INSTALL_HINT}") from None
    parts = re.findall(r"\d+", getattr(ray, "__version__", "0"))[:2]
    if tuple(int(p) for p in parts) < (2, 9):
        raise KgtoolError(f"--backend ray needs ray>=2.9 (found {ray.__version__}): {INSTALL_HINT}")
    return ray


def backend_options(backend: str, address: str | None = None, max_staleness: int | None = None
                    ) -> RayOptions | None:
    """The CLI's ``--backend/--address/--max-staleness`` checked: RayOptions for ray, None for local."""
    if backend not in ("local", "ray"):
        raise KgtoolError(f"--backend must be local or ray (got {backend!r})")
    if backend == "local":
        if address is not None or max_staleness is not None:
            raise KgtoolError("--address and --max-staleness apply to --backend ray only")
        return None
    require_ray()
    return RayOptions(address=address, max_staleness=max_staleness)


_OWNED = False  # whether kgtool called ray.init (and so disconnects / stops the private instance at the end)


def connect(options: RayOptions, workers: int) -> bool:
    """Join the cluster of ``options`` (or start a private local instance); True when this call started Ray.

    Already connected (``ray.init`` called by the caller, e.g. a notebook or the tests): that connection is used
    and left open at the end.
    """
    global _OWNED
    ray = require_ray()
    if ray.is_initialized():
        return False

    common = dict(namespace=NAMESPACE, log_to_driver=False, logging_level=logging.WARNING)
    if options.address is None:
        cpus = options.num_cpus or max(int(np.ceil(workers * options.worker_cpus)), os.cpu_count() or 1)
        try:
            ray.init(num_cpus=cpus, include_dashboard=False, _node_ip_address="127.0.0.1", **common)
        except Exception as exc:  # Ray raises many kinds here; all mean "no local instance"
            raise KgtoolError(f"cannot start a local Ray instance ({first_line(exc)})") from None
        _OWNED = True
        return True
    if options.address != "auto":  # fail in seconds, not after Ray's long retries, when nothing listens there

        host, _, port = options.address.removeprefix("ray://").rpartition(":")
        try:
            socket.create_connection((host, int(port)), timeout=5).close()
        except OSError as exc:
            raise KgtoolError(f"--address {options.address}: no Ray cluster answers there ({exc.strerror or exc}); "
                              "start one with `ray start --head` (see docs/ray.md)") from None
    try:
        ray.init(address=options.address, **common)
    except Exception as exc:
        raise KgtoolError(f"--address {options.address}: cannot connect to a Ray cluster ({first_line(exc)}); "
                          "start one with `ray start --head` (see docs/ray.md)") from None
    _OWNED = True
    return True


def release() -> None:
    """Disconnect from Ray (stopping a private local instance) when kgtool connected; else leave it."""
    global _OWNED
    if _OWNED:
        _OWNED = False
        import ray  # lazy: ray

        ray.shutdown()


def first_line(exc: BaseException) -> str:
    """``Type: first line of the message`` (at most 200 characters of it), for one-line errors."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200]}" if text else type(exc).__name__
