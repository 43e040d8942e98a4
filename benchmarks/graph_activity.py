"""Graph-stage activity of every checkpoint of a run, over the states of its validation floorplans.

    python benchmarks/graph_activity.py RUN [RUN ...] [--out outputs] [--targets-per-state 2]

For each checkpoint left in the run's folder: the active (> 0) fraction of each graph stage
(kgtool.agents.graph_activity) over every state of the validation floorplans (17-20 of each room), each with
a few of the room's targets drawn from a fixed seed, and the context stage's weights (a dead stage's do not
move between checkpoints). Training records the same fractions over the states its validation episodes visit
(validation.csv's graph_active); this reads them for runs made before that column, or for any checkpoint.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np
import torch

from kgtool.agents.graph_activity import record_graph_activity
from kgtool.artifacts import ArtifactStore
from kgtool.scenes.store import load_scene_set
from kgtool.train.checkpoints import CHECKPOINT_DIR, load_trained_agent
from kgtool.vocab import DEFAULT_ROOMS


def checkpoints_of(run_path: Path) -> list[Path]:
    """The run's checkpoint files in episode order."""
    files = sorted((run_path / CHECKPOINT_DIR).glob("checkpoint-ep*.pt"))
    return sorted(files, key=lambda p: int(re.sub(r"\D", "", p.stem) or 0))


def activity(agent, scene_set, per_state: int, seed: int = 0) -> dict[str, float]:
    """Active fractions of each stage over every validation state with ``per_state`` targets each."""
    rng = np.random.default_rng(seed)
    model = agent.model.eval()
    with torch.no_grad(), record_graph_activity(model) as tally:
        for room in DEFAULT_ROOMS.values():
            targets = [t for t in room.targets if t in agent.types]
            for fp in room.val:
                if fp not in scene_set.scenes:
                    continue
                world = scene_set.world(fp)
                n = len(world.states)
                states = np.repeat(np.arange(n), per_state)
                tgt = rng.choice(targets, size=len(states))
                obs = agent.observation_builder.build(world, states, list(tgt))
                model(obs, model.initial_state(len(states)))
    return tally.fractions()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--out", default="outputs")
    ap.add_argument("--targets-per-state", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(1)
    store = ArtifactStore(Path(args.out))
    scene_set = load_scene_set(store, None)
    for ref in args.runs:
        run = store.resolve(ref, "runs")
        print(f"{run.ref}")
        for path in checkpoints_of(run.path):
            agent = load_trained_agent(store, run.ref, checkpoint=path)
            frac = activity(agent, scene_set, args.targets_per_state)
            w3 = getattr(agent.model, "W3", None)
            weights = " ".join(f"{v:+.3f}" for v in w3.weight.detach().flatten().tolist()) if w3 is not None else ""
            stages = "  ".join(f"{k} {v:6.1%}" for k, v in frac.items())
            print(f"  {path.name}  episodes {agent.episodes_trained:>7,}  {stages}  W3 [{weights}]")


if __name__ == "__main__":
    main()
