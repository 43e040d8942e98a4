"""The Ray backend of `kgtool train` against the local backend, in one run, on this machine.

1. Throughput: the real trainer (``kgtool.train.runs.train``, MJOLNIR-o at the paper's size, no validation)
   for ``--seconds`` with ``--workers`` workers, once with ``--backend local`` (worker processes, Hogwild on
   shared memory) and once with ``--backend ray`` (parameter-server actor + rollout-worker actors on a private
   local Ray instance, started before the clock runs). Episodes/s of each and their ratio.
2. Per-update overhead: what one A3C update costs on top of the local backend's in-process work, measured
   with the real model: the local worker copies the shared weights (``load_state_dict``) and steps the shared
   Adam; the Ray worker pulls the weights from the parameter server and pushes its gradient there
   (serialisation, object store, two actor calls). Each side is timed ``--updates`` times.
3. A projection of cluster throughput from those numbers (compute per update from the local run, transfer
   per update from its bytes over a given network, the parameter server's serial work per update).

    nice -n 10 python benchmarks/train_ray.py --out benchmarks/_work/out --seconds 60 --workers 2

``--out`` is an artifact store holding graph, embeddings, scenes and m (``kgtool build-graph``,
``export-glove``, ``scenes generate``, ``build-m --room all``); the runs go to a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

from kgtool.jsonio import load_json


class CpuMeter:
    """CPU seconds (user + sys) of this process and all its descendants (worker processes; for Ray the GCS,
    raylet and actor processes), sampled from /proc every 0.2 s so processes that end are counted too."""

    def __init__(self):
        import threading

        self.tick = os.sysconf("SC_CLK_TCK")
        self.first: dict[int, float] = {}
        self.last: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _sample(self) -> None:
        me = os.getpid()
        parent: dict[int, int] = {}
        cpu: dict[int, float] = {}
        for d in os.listdir("/proc"):
            if not d.isdigit():
                continue
            try:
                with open(f"/proc/{d}/stat") as fh:
                    f = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parent[int(d)] = int(f[1])
            cpu[int(d)] = (int(f[11]) + int(f[12])) / self.tick
        for pid, c in cpu.items():
            q, hops = pid, 0
            while q not in (0, 1, me) and hops < 20:
                q, hops = parent.get(q, 0), hops + 1
            if q == me:
                self.first.setdefault(pid, c)
                self.last[pid] = c

    def _loop(self) -> None:
        while not self._stop.wait(0.2):
            self._sample()

    def __enter__(self):
        self._sample()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self._sample()

    @property
    def seconds(self) -> float:
        return sum(self.last[p] - self.first[p] for p in self.last)


def trainer_run(inputs, backend: str, workers: int, seconds: float, envs: int, root: Path) -> dict:
    from kgtool.artifacts import ArtifactStore
    from kgtool.train.config import TrainConfig
    from kgtool.train.runs import train

    cfg = TrainConfig(model="mjolnir-o", minutes=seconds / 60, workers=workers, envs_per_worker=envs,
                      val_episodes_per_room=0, checkpoint_every=10**9, checkpoint_minutes=10**6,
                      name=f"bench-{backend}")
    t0 = time.perf_counter()
    with CpuMeter() as meter:
        r = train(ArtifactStore(root / backend), cfg, inputs=inputs, progress=False, backend=backend)
    total = time.perf_counter() - t0
    session = r.artifact.manifest["sessions"][-1]
    # steady state: from the first to the last episode record (leaves out starting the workers / actors)
    import csv

    with open(r.artifact.path / "episodes.csv", newline="") as fh:
        rows = [(int(x["episode"]), float(x["wall_s"]), int(x["frames"])) for x in csv.DictReader(fh)]
    (e0, w0, f0), (e1, w1, f1) = rows[0], rows[-1]
    out = {"backend": backend, "workers": workers, "episodes": r.session_episodes, "frames": r.frames,
           "wall_s": r.wall_s, "total_s": total, "first_episode_s": w0,
           "episodes_per_s": (e1 - e0) / (w1 - w0), "frames_per_s": (f1 - f0) / (w1 - w0),
           "episodes_per_s_with_start": r.session_episodes / r.wall_s,
           "cpu_s": meter.seconds, "cpu_ms_per_episode": 1000 * meter.seconds / max(1, r.session_episodes)}
    if "ray" in session:
        out["ray"] = session["ray"]
    return out


def overhead(inputs, updates: int) -> dict:
    """Per-update cost of the local backend's weight copy + Adam step vs the Ray pull + push, real model."""
    import numpy as np
    import ray

    from kgtool.agents.registry import make_model
    from kgtool.train.a3c import SharedAdam
    from kgtool.train.ray_actors import ParameterServer

    mi = inputs.model_inputs(False, 512, 0.25)
    torch.manual_seed(0)
    shared = make_model("mjolnir-o", **mi)
    shared.share_memory()
    opt = SharedAdam(shared.parameters(), lr=1e-4).share_memory()
    local = make_model("mjolnir-o", **mi)
    params = list(local.parameters())
    grads_t = [torch.randn_like(p) * 1e-3 if p.requires_grad else None for p in params]
    n_params = sum(p.numel() for p in params if p.requires_grad)
    weight_bytes = sum(v.numel() * v.element_size() for v in shared.state_dict().values())
    grad_bytes = sum(g.numel() * 4 for g in grads_t if g is not None)

    def local_update():
        local.load_state_dict(shared.state_dict())  # the worker's sync before a rollout
        for sp, g in zip(shared.parameters(), grads_t):  # its clipped gradient onto the shared model
            sp.grad = g
        opt.step()

    # the Ray worker's side, run inside an actor as in training
    @ray.remote(num_cpus=1)
    class Probe:
        def __init__(self, grads):
            torch.set_num_threads(1)
            self.local = make_model("mjolnir-o", **mi)
            self.grads = grads

        def run(self, ps, n):
            times, pulls, pushes, ser = [], [], [], []
            version = None
            for _ in range(n):
                t0 = time.perf_counter()
                w, version = ray.get(ps.get_weights.remote(None))  # always a full copy, as after another's update
                self.local.load_state_dict({k: torch.from_numpy(v) for k, v in w.items()})
                t1 = time.perf_counter()
                ray.get(ps.apply_gradients.remote(self.grads, version))
                t2 = time.perf_counter()
                pulls.append(t1 - t0)
                pushes.append(t2 - t1)
                times.append(t2 - t0)
                t3 = time.perf_counter()
                ray.put(self.grads)  # serialisation into the object store alone
                ser.append(time.perf_counter() - t3)
            return times, pulls, pushes, ser

    import warnings

    warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
    ps = ray.remote(ParameterServer).options(num_cpus=0).remote(
        "mjolnir-o", mi, shared.state_dict(), None, 1e-4, True, 10**6)
    probe = Probe.remote([None if g is None else g.numpy() for g in grads_t])
    ray.get(probe.run.remote(ps, 3))  # warm-up
    times, pulls, pushes, ser = ray.get(probe.run.remote(ps, updates))
    stats = ray.get(ps.stats.remote())
    local_times = []
    for _ in range(3):
        local_update()
    for _ in range(updates):
        t0 = time.perf_counter()
        local_update()
        local_times.append(time.perf_counter() - t0)
    ray.kill(probe)
    ray.kill(ps)
    med = statistics.median
    return {"parameters": n_params, "weight_bytes": weight_bytes, "grad_bytes": grad_bytes, "updates": updates,
            "local_update_ms": 1000 * med(local_times), "ray_update_ms": 1000 * med(times),
            "ray_pull_ms": 1000 * med(pulls), "ray_push_ms": 1000 * med(pushes),
            "ray_put_grads_ms": 1000 * med(ser), "ps_apply_ms": float(stats["apply_ms"]),
            "ps_apply_cpu_ms": float(stats["apply_cpu_ms"]),
            "overhead_ms": 1000 * (med(times) - med(local_times)),
            "ray_update_p90_ms": 1000 * float(np.percentile(times, 90))}


def projection(local: dict, oh: dict, envs: int, gbit: tuple[float, ...], workers: tuple[int, ...]) -> list[dict]:
    """Cluster episodes/s with one dedicated core per worker.

    A worker's cycle per update (one update per batch of ``envs`` episodes at the default rollout length) is
    its compute, ``envs`` x the local backend's CPU seconds per episode (measured, so independent of how
    loaded this machine was), plus the wire time of one weight pull and one gradient push over the link, plus
    the measured per-update cost of the Ray calls on loopback (which includes the server's Adam step). The
    parameter server applies updates one at a time (CPU time of its Adam step, measured) and every update's
    bytes pass through its link, so the cluster cannot exceed ``envs / (apply + bytes / link)`` episodes/s.
    """
    compute_s = envs * local["cpu_ms_per_episode"] / 1000
    moved = oh["weight_bytes"] + oh["grad_bytes"]
    rows = []
    for g in gbit:
        link = g * 1e9 / 8  # bytes/s
        cycle = compute_s + moved / link + oh["ray_update_ms"] / 1000
        cap = envs / (oh.get("ps_apply_cpu_ms", oh["ps_apply_ms"]) / 1000 + moved / link)
        for w in workers:
            eps = min(w * envs / cycle, cap)
            rows.append({"gbit": g, "workers": w, "episodes_per_s": eps, "ps_bound": w * envs / cycle > cap,
                         "cap_episodes_per_s": cap, "cycle_s": cycle, "compute_s": compute_s,
                         "hours_for_5M": 5e6 / eps / 3600})
    return rows


def print_projection(proj: list[dict]) -> None:
    for row in proj:
        print(f"projection {row['gbit']:g} Gbit/s, {row['workers']:3d} workers: {row['episodes_per_s']:7.1f} ep/s "
              f"(5M episodes in {row['hours_for_5M']:.1f} h){'  parameter-server bound' if row['ps_bound'] else ''}")


GBIT = (1.0, 10.0, 25.0)
WORKERS = (1, 2, 4, 8, 16, 64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="benchmarks/_work/out", help="artifact store with graph, embeddings, m, scenes")
    ap.add_argument("--seconds", type=float, default=60.0, help="training wall time of each backend")
    ap.add_argument("--workers", type=int, default=2, help="workers of both backends")
    ap.add_argument("--envs", type=int, default=8, help="episodes per worker stepped together")
    ap.add_argument("--updates", type=int, default=40, help="timed updates of the overhead measurement")
    ap.add_argument("--json", help="also write the results to this JSON file")
    ap.add_argument("--reproject", metavar="JSON", help="only recompute the projection from an earlier --json file")
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.reproject:
        saved = load_json(args.reproject)
        print_projection(projection(saved["local"], saved["overhead"], saved["envs"], GBIT, WORKERS))
        return

    import ray

    from kgtool.artifacts import ArtifactStore
    from kgtool.train.inputs import resolve_inputs

    store = ArtifactStore(args.out)
    t0 = time.perf_counter()
    inputs = resolve_inputs(store, graph=None, embeddings=None, scenes=None,
                            rooms=("kitchen", "living_room", "bedroom", "bathroom"), partial_reward=True,
                            max_episode_steps=30)
    print(f"inputs: {len(inputs.train_worlds)} training floorplans, V={len(inputs.types)} "
          f"(prepared in {time.perf_counter() - t0:.1f} s)", flush=True)
    t0 = time.perf_counter()
    ray.init(num_cpus=args.workers, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False,
             namespace="kgtool")
    ray_start = time.perf_counter() - t0
    print(f"ray {ray.__version__}: local instance started in {ray_start:.1f} s", flush=True)
    result: dict = {"machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                                "python": sys.version.split()[0], "torch": torch.__version__,
                                "ray": ray.__version__, "load_avg_start": os.getloadavg()},
                    "seconds": args.seconds, "workers": args.workers, "envs": args.envs, "ray_start_s": ray_start}
    with tempfile.TemporaryDirectory(prefix="kgtool-ray-bench-") as tmp:
        runs = {}
        for backend in ("local", "ray"):
            runs[backend] = trainer_run(inputs, backend, args.workers, args.seconds, args.envs, Path(tmp))
            r = runs[backend]
            print(f"{backend:5s}: {r['episodes']} episodes in {r['wall_s']:.1f} s; steady state "
                  f"{r['episodes_per_s']:.2f} "
                  f"ep/s, {r['frames_per_s']:.0f} frames/s; first episode after {r['first_episode_s']:.1f} s; "
                  f"{r['episodes_per_s_with_start']:.2f} ep/s counting the start (whole call {r['total_s']:.1f} s); "
                  f"CPU {r['cpu_s']:.1f} s = {r['cpu_ms_per_episode']:.1f} ms per episode", flush=True)
    result.update(runs)
    result["ratio_ray_over_local"] = runs["ray"]["episodes_per_s"] / runs["local"]["episodes_per_s"]
    result["cpu_ratio_ray_over_local"] = runs["ray"]["cpu_ms_per_episode"] / runs["local"]["cpu_ms_per_episode"]
    print(f"ray / local episodes/s (steady state): {result['ratio_ray_over_local']:.3f}; CPU per episode: "
          f"{result['cpu_ratio_ray_over_local']:.3f}")
    if "ray" in runs["ray"]:
        s = runs["ray"]["ray"]
        print(f"ray run: {s['updates_applied']} updates, {s['stale_dropped']} stale dropped, staleness mean "
              f"{s['staleness_mean']}, pull {s['pull_ms']} ms, push {s['push_ms']} ms per update")
    oh = overhead(inputs, args.updates)
    result["overhead"] = oh
    print(f"model: {oh['parameters']:,} parameters, weights {oh['weight_bytes'] / 1e6:.2f} MB, gradient "
          f"{oh['grad_bytes'] / 1e6:.2f} MB")
    print(f"per update: local copy + Adam {oh['local_update_ms']:.2f} ms; ray pull {oh['ray_pull_ms']:.2f} + push "
          f"{oh['ray_push_ms']:.2f} = {oh['ray_update_ms']:.2f} ms (p90 {oh['ray_update_p90_ms']:.2f}); overhead "
          f"{oh['overhead_ms']:.2f} ms; ray.put(gradient) {oh['ray_put_grads_ms']:.2f} ms; server apply "
          f"{oh['ps_apply_ms']:.2f} ms ({oh['ps_apply_cpu_ms']:.2f} ms CPU)")
    proj = projection(runs["local"], oh, args.envs, GBIT, WORKERS)
    result["projection"] = proj
    print_projection(proj)
    result["machine"]["load_avg_end"] = os.getloadavg()
    ray.shutdown()
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2, default=str))


if __name__ == "__main__":
    main()
