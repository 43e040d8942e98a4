"""Inside a trained mjolnir-zs: where its attention goes and whether it stops when the target is in view.

    python benchmarks/zs_inside.py RUN [RUN ...] [--out outputs] [--controls own empty rewired]

For every state of the validation floorplans at which a target is visible, each of the room's targets that is
visible there: the attention weight (mean over heads) on the target's own node, and the probability of Done,
from the initial recurrent state, with the run's own graph and with each control graph at test time
(kgtool.evaluate.graph_controls). Held-out targets (the run's ``holdout_targets``) and trained ones are
reported apart: a model that learnt what each type is for may ignore a type that was never a goal.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from kgtool.actions import DONE
from kgtool.artifacts import ArtifactStore
from kgtool.evaluate.graph_controls import with_graph
from kgtool.graph.controls import control_adjacency
from kgtool.scenes.store import load_scene_set
from kgtool.train.checkpoints import load_checkpoint, load_trained_agent
from kgtool.vocab import DEFAULT_ROOMS


def target_attention(model, obs) -> torch.Tensor:
    """(B,) attention weight on each state's target node, mean over the heads."""
    w = model.attention(model.node_features(obs.context, obs.target), obs.target)[:, :, 0, :]  # (B, H, V)
    return w.mean(dim=1)[torch.arange(len(obs.target)), obs.target]


def visible_target_states(agent, scene_set):
    """(world, states, targets) per validation floorplan: every (state, target) with the target in view."""
    types = list(agent.types)
    for room in DEFAULT_ROOMS.values():
        targets = [t for t in room.targets if t in types]
        for fp in room.val:
            if fp not in scene_set.scenes:
                continue
            world = scene_set.world(fp)
            states = np.arange(len(world.states))
            obs = agent.observation_builder.build(world, np.repeat(states, len(targets)),
                                                  targets * len(states))
            visible = obs.context[torch.arange(len(obs.target)), obs.target, 0] > 0
            keep = visible.nonzero().flatten().numpy()
            if len(keep):
                tgt = [targets[i % len(targets)] for i in keep]
                yield world, np.repeat(states, len(targets))[keep], tgt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--out", default="outputs")
    ap.add_argument("--controls", nargs="+", default=["own", "empty", "rewired"])
    args = ap.parse_args()
    torch.set_num_threads(1)
    store = ArtifactStore(Path(args.out))
    scene_set = load_scene_set(store, None)
    for ref in args.runs:
        agent = load_trained_agent(store, ref)
        run = store.resolve(ref, "runs")
        data = load_checkpoint(agent.checkpoint_path)
        held = set(agent.config.get("holdout_targets") or ())
        batches = list(visible_target_states(agent, scene_set))
        print(f"{run.ref}: held out {sorted(held) or 'none'}; {sum(len(s) for _, s, _ in batches)} visible-target "
              "states of the validation floorplans")
        for control in args.controls:
            if control == "own":
                model = agent.model.eval()
            else:
                graph = np.asarray(data["model_inputs"]["adjacency"])
                model = with_graph(data, {"adjacency": control_adjacency(graph, control, 0)})
            rows: dict[str, list[tuple[float, float]]] = {"held out": [], "trained": []}
            with torch.no_grad():
                for world, states, tgt in batches:
                    obs = agent.observation_builder.build(world, states, tgt)
                    logits, _, _ = model(obs, model.initial_state(len(states)))
                    p_done = torch.softmax(logits, dim=1)[:, DONE]
                    att = target_attention(model, obs)
                    for t, a, p in zip(tgt, att.tolist(), p_done.tolist()):
                        rows["held out" if t in held else "trained"].append((a, p))
            for kind, vals in rows.items():
                if vals:
                    a, p = np.mean(vals, axis=0)
                    print(f"  {control:8s} {kind:9s} n={len(vals):6d}  attention on the target {a:.3f}  "
                          f"P(Done) {p:.3f}")


if __name__ == "__main__":
    main()
