"""The released MJOLNIR code's evaluation and kgtool's, of the same MJOLNIR-o checkpoint on the same episodes.

Given a checkout of cassieqiuyd/MJOLNIR (``--release``; its code is run, never copied into this project) and a
kgtool store (``--out``) holding a ``kgtool scenes export --format mjolnir`` artifact (``--export``) and the
checkpoint (``--run``: a kgtool ``mjolnir-o`` run, written in the release's layout by
``kgtool.train.release_import.release_state_dict``; or ``--checkpoint``: a release-layout ``.dat``):

1. copies the release into a temporary folder and patches the copy, only where today's Python stack breaks it:
   ``torchvision`` imports are wrapped in ``try``/``except ImportError`` (MJOLNIR_O never calls torchvision),
   and its ``node_link_graph(graph_json)`` gets ``edges="links"`` (networkx >= 3.6 reads "edges" by default);
2. links the export's ``data/`` and ``test_val_split/`` into the copy and runs, per room, at nice 19::

       python main.py --eval --test_or_val test --episode_type TestValEpisode --load_model CKPT \\
           --model MJOLNIR_O --results_json ROOM.json --scene_types ROOM

   (the README's evaluation command plus ``--scene_types``), then reads each episode's outcome from the action
   log it writes (``saved_action_ROOM.log``: a "Scene ... Navigating towards" line per episode, one line per
   action, "Success: True" when Done saw the target) and checks the log's means against ``ROOM.json``;
3. imports the same checkpoint into kgtool (``kgtool runs import --format mjolnir-o``: the release's box rule)
   and evaluates it with ``kgtool eval`` on the same pickles read back (``kgtool episodes --savn``); with
   ``--run`` also the run itself (kgtool's largest-instance rule), which measures the box rule's effect;
4. prints SR / SPL of each with 95 % bootstrap intervals and the paired differences, over the episodes both ran.

    python benchmarks/mjolnir_release_eval.py --release /path/to/MJOLNIR --out STORE --export NAME --run RUN \\
        --scenes builtin --rooms kitchen
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from kgtool.jsonio import load_json

RELEASE_EPISODES = 250  # main_eval.py: 250 episodes per room
_TORCHVISION = re.compile(r"^(\s*)((?:import torchvision\S*|from torchvision\S* import .*?)(?: as \w+)?)\s*$", re.M)


def patched_copy(release: Path, dest: Path) -> list[str]:
    """Copy the release's code into ``dest`` and apply the two compatibility patches; returns what changed."""
    shutil.copytree(release, dest, ignore=shutil.ignore_patterns(".git", "data", "test_val_split", "trained_models",
                                                                 "pretrained_models", "*.log"))
    changed = []
    for py in sorted(dest.rglob("*.py")):
        text = py.read_text(encoding="utf-8")
        new = _TORCHVISION.sub(lambda m: f"{m[1]}try:\n{m[1]}    {m[2]}\n{m[1]}except ImportError:\n{m[1]}    pass",
                               text)
        new = re.sub(r"node_link_graph\(\s*graph_json\s*\)", 'node_link_graph(graph_json, edges="links")', new)
        if new != text:
            py.write_text(new, encoding="utf-8")
            changed.append(str(py.relative_to(dest)))
    return changed


def kgtool(*args: str, out: Path) -> str:
    p = subprocess.run(["nice", "-n", "19", sys.executable, "-m", "kgtool", *args, "--out", str(out)],
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"kgtool {' '.join(args)} failed:\n{p.stdout}{p.stderr}")
    return p.stdout


def parse_action_log(path: Path) -> list[dict]:
    """Per episode of a release action log: scene, target, actions taken, success."""
    episodes: list[dict] = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        m = re.match(r"Scene (\S+) Navigating towards: (\S+)", line)
        if m:
            episodes.append({"scene": m[1], "target": m[2], "length": 0, "success": False})
        elif line.startswith("{'action'") and episodes:
            episodes[-1]["length"] += 1
        elif line.startswith("Success:") and episodes:
            episodes[-1]["success"] = line.split(":", 1)[1].strip() == "True"
    return episodes


def run_release(copy: Path, ckpt: Path, room: str, python: str, log: Path) -> tuple[list[dict], dict, float]:
    results = copy / f"{room}.json"
    cmd = ["nice", "-n", "19", python, "main.py", "--eval", "--test_or_val", "test", "--episode_type", "TestValEpisode",
           "--load_model", str(ckpt), "--model", "MJOLNIR_O", "--results_json", results.name, "--scene_types", room]
    t0 = time.time()
    with open(log, "a", encoding="utf-8") as fh:
        fh.write("$ " + " ".join(cmd[3:]) + "\n")
        fh.flush()
        p = subprocess.run(cmd, cwd=copy, stdout=fh, stderr=subprocess.STDOUT)
    seconds = time.time() - t0
    if p.returncode != 0 or not results.is_file():
        raise SystemExit(f"the release's evaluation of {room} failed (exit {p.returncode}); see {log}")
    return parse_action_log(copy / f"saved_action_{room}.log"), load_json(results), seconds


def kgtool_rows(eval_path: Path, model: str) -> dict[str, dict]:
    with open(eval_path / "episodes.csv", newline="", encoding="utf-8") as fh:
        return {r["episode_id"]: r for r in csv.DictReader(fh) if r["model"] == model and r["stop"] == "sampled"}


def ci(values: np.ndarray, seed: int = 0, n: int = 4000) -> tuple[float, float, float]:
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), size=(n, len(values)))].mean(axis=1)
    lo, hi = np.quantile(means, [0.025, 0.975])
    return float(values.mean()), float(lo), float(hi)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--release", type=Path, required=True, help="checkout of cassieqiuyd/MJOLNIR")
    ap.add_argument("--out", type=Path, required=True, help="kgtool store")
    ap.add_argument("--export", required=True, help="the mjolnir export artifact (name or mjolnir/NAME/vN)")
    ap.add_argument("--run", help="a kgtool mjolnir-o run (written in the release's checkpoint layout)")
    ap.add_argument("--checkpoint", type=Path, help="or a release-layout MJOLNIR_O state dict (.dat)")
    ap.add_argument("--scenes", default=None, help="the scene set the export came from")
    ap.add_argument("--rooms", default="kitchen")
    ap.add_argument("--python", default=sys.executable, help="interpreter for the release (with its packages)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--keep", type=Path, help="keep the patched copy and logs here")
    args = ap.parse_args()
    if (args.run is None) == (args.checkpoint is None):
        raise SystemExit("give --run or --checkpoint")
    import torch

    from kgtool.artifacts import ArtifactStore
    from kgtool.train.checkpoints import load_trained_agent
    from kgtool.train.release_import import release_state_dict

    store = ArtifactStore(args.out)
    export = store.resolve(args.export, "mjolnir").path
    rooms = [r.strip() for r in args.rooms.split(",") if r.strip()]
    work = args.keep or Path(tempfile.mkdtemp(prefix="mjolnir-release-"))
    work.mkdir(parents=True, exist_ok=True)
    copy = work / "MJOLNIR"
    if copy.exists():
        shutil.rmtree(copy)
    changed = patched_copy(args.release, copy)
    (copy / "data").symlink_to(export / "data")
    (copy / "test_val_split").symlink_to(export / "test_val_split")
    ckpt = args.checkpoint
    if args.run is not None:
        agent = load_trained_agent(store, args.run)
        ckpt = work / "kgtool_mjolnir_o.dat"
        torch.save(release_state_dict(agent.model.state_dict()), ckpt)
    tag = f"rel{os.getpid()}"
    kgtool("runs", "import", str(ckpt), "--format", "mjolnir-o", "--name", f"{tag}-imported", out=args.out)
    pkls = [str(export / "test_val_split" / f"{room}_test.pkl") for room in rooms]
    kgtool("episodes", *sum((["--savn", p] for p in pkls), []), *(["--scenes", args.scenes] if args.scenes else []),
           "--name", tag, out=args.out)
    runs = [f"{tag}-imported"] + ([args.run] if args.run else [])
    t0 = time.time()
    kgtool("eval", *sum((["--run", r] for r in runs), []), "--episodes", tag, "--stop", "sampled",
           "--workers", str(args.workers), "--name", tag, *(["--scenes", args.scenes] if args.scenes else []),
           out=args.out)
    kg_seconds = time.time() - t0
    eval_path = store.resolve(tag, "eval").path
    log = work / "release_eval.log"
    load0 = os.getloadavg()
    rel: dict[str, tuple[bool, float]] = {}
    rel_seconds = 0.0
    means = {}
    for room in rooms:
        eps, summary, sec = run_release(copy, ckpt, room, args.python, log)
        rel_seconds += sec
        means[room] = summary
        opt = {r["episode_id"]: int(r["optimal_length"]) for r in kgtool_rows(eval_path, f"{tag}-imported").values()}
        for i, e in enumerate(eps):
            eid = f"{room}_test-{i:04d}"
            o = opt.get(eid, 0)
            rel[eid] = (e["success"], o / e["length"] if e["success"] and e["length"] else 0.0)
        print(f"# release {room}: {len(eps)} episodes in its log; its {room}.json: success "
              f"{summary.get('success'):.4f}, "
              f"spl {summary.get('spl'):.4f}; from the log: success "
              f"{np.mean([e['success'] for e in eps]):.4f}")
    print(f"# {platform.node()}, torch {torch.__version__}, Python {platform.python_version()}; release patched in "
          f"{len(changed)} files ({', '.join(changed)}); load average before {load0[0]:.2f}, after "
          f"{os.getloadavg()[0]:.2f}")
    print(f"# release evaluation {rel_seconds:.0f} s, kgtool evaluation {kg_seconds:.0f} s (both at nice 19)")
    rows = {label: kgtool_rows(eval_path, label) for label in runs}
    ids = sorted(set(rel) & set(rows[f"{tag}-imported"]))
    table = {"release main.py --eval": (np.array([rel[i][0] for i in ids], float), np.array([rel[i][1] for i in ids]))}
    for label in runs:
        r = rows[label]
        name = "kgtool eval, release box rule" if label.endswith("-imported") else "kgtool eval, run's own box rule"
        table[name] = (np.array([float(r[i]["success"] in ("1", "True", "true")) for i in ids]),
                       np.array([float(r[i]["spl"]) for i in ids]))
    print(f"\n{len(ids)} episodes ({', '.join(rooms)}) of {args.export}, checkpoint {ckpt.name}\n")
    print("| evaluator | SR % [95 %] | SPL % [95 %] |")
    print("|---|---|---|")
    for name, (sr, spl) in table.items():
        a, b = ci(sr), ci(spl)
        print(f"| {name} | {100 * a[0]:.1f} [{100 * a[1]:.1f}, {100 * a[2]:.1f}] | {100 * b[0]:.1f} "
              f"[{100 * b[1]:.1f}, {100 * b[2]:.1f}] |")
    base_sr, base_spl = table["release main.py --eval"]
    print("\n| paired difference (minus the release) | SR points [95 %] | SPL points [95 %] |")
    print("|---|---|---|")
    for name, (sr, spl) in table.items():
        if name.startswith("release"):
            continue
        a, b = ci(sr - base_sr, seed=1), ci(spl - base_spl, seed=2)
        print(f"| {name} | {100 * a[0]:+.1f} [{100 * a[1]:+.1f}, {100 * a[2]:+.1f}] | {100 * b[0]:+.1f} "
              f"[{100 * b[1]:+.1f}, {100 * b[2]:+.1f}] |")
    print(f"\n# work folder: {work}")


if __name__ == "__main__":
    main()
