"""Tiny hand-checkable worlds and scripted agents for the evaluation tests."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from kgtool.actions import ACTIONS
from kgtool.artifacts import ArtifactStore
from kgtool.scenes.model import Scene, SceneObject
from kgtool.sim.world import World

MA, RL, RR, LU, LD, DONE = range(6)
TYPES = ("Mug", "CounterTop", "Painting", "Sofa", "Apple")


def corridor_scene(floorplan: int = 21, room: str = "kitchen", target: str = "Mug",
                   parent: str = "CounterTop") -> Scene:
    """A 1 x 6 corridor along z (x = 0, z = 0 .. 1.25), the target at z = 2.0 ahead, a parent to the right.

    From the start 0.00|0.00|0|0 the target is first visible after two MoveAhead (z = 0.5): optimal length
    3 nodes. At z = 0.5 facing 45 degrees both the target and the parent are visible.
    """
    reach = np.array([[0.0, z * 0.25] for z in range(6)])
    objs = (SceneObject(f"{target}|+0.00|+0.90|+2.00", target, (0.0, 0.9, 2.0), (0.1, 0.1, 0.1)),
            SceneObject(f"{parent}|+1.00|+0.45|+0.50", parent, (1.0, 0.45, 0.5), (0.5, 0.9, 0.5)))
    return Scene(floorplan, room, reach, objs)


class FakeSceneSet:
    """Stands in for kgtool.scenes.store.SceneSet: scenes, floorplans(), world(), artifact."""

    def __init__(self, scenes: list[Scene], ref: str = "scenes/test/v1"):
        self.scenes = {s.floorplan: s for s in scenes}
        self._worlds: dict[int, World] = {}
        self.artifact = SimpleNamespace(ref=ref, path=Path("/nonexistent"), name="test", version=1)

    def floorplans(self, room=None, split=None):
        from kgtool.vocab import room_by_name

        fps = sorted(f for f, s in self.scenes.items() if room is None or s.room_type == room)
        if split is not None and room is not None:
            fps = [f for f in fps if f in room_by_name(room).split(split)]
        return fps

    def world(self, fp, config=None):
        if fp not in self._worlds:
            self._worlds[fp] = World(self.scenes[fp])
        return self._worlds[fp]


class ScriptedModel(torch.nn.Module):
    """Plays a fixed action plan (the last action repeats); logits put all mass on the planned action."""

    def __init__(self, plan):
        super().__init__()
        self.plan = [ACTIONS.index(a) if isinstance(a, str) else int(a) for a in plan]

    def initial_state(self, batch):
        return torch.zeros(batch, dtype=torch.int64)

    def forward(self, obs, state):
        b = obs.batch_size
        step = state if state is not None else torch.zeros(b, dtype=torch.int64)
        idx = torch.clamp(step, max=len(self.plan) - 1)
        actions = torch.tensor(self.plan)[idx]
        logits = torch.full((b, 6), -1e9)
        logits[torch.arange(b), actions] = 0.0
        return logits, torch.zeros(b, 1), step + 1


def scripted(plan, label="scripted", types=TYPES):
    from kgtool.agents.observation import ObservationBuilder
    from kgtool.evaluate.models import EvalModel

    rng = np.random.default_rng(0)
    builder = ObservationBuilder(types, rng.normal(size=(len(types), 8)).astype(np.float32))
    return EvalModel(label, "scripted", ScriptedModel(plan), builder, tuple(types))


def make_run(store: ArtifactStore, name: str, types: tuple[str, ...], with_checkpoint: bool = True,
             config: dict | None = None):
    """A runs artifact holding one checkpoint of an untrained (tiny) MJOLNIR-o over ``types``; ``config``: its
    config.json (default ``{"model": "mjolnir-o"}``)."""
    import json

    import torch

    from kgtool.agents.registry import make_model
    from kgtool.train.checkpoints import save_checkpoint

    rng = np.random.default_rng(0)
    v = len(types)
    adj = (rng.random((v, v)) < 0.4).astype(np.int64)
    wv = rng.normal(size=(v, 8)).astype(np.float32)
    inputs = {"types": types, "adjacency": adj, "adjacency_weighted": adj, "word_vectors": wv, "hidden_size": 16,
              "dropout": 0.0, "train_adjacency": False}
    torch.manual_seed(0)
    model = make_model("mjolnir-o", **inputs)
    build = store.begin("runs", name, params={"model": "mjolnir-o", "types": list(types)})
    with build as wd:
        (wd / "config.json").write_text(json.dumps(config or {"model": "mjolnir-o"}))
        (wd / "validation.csv").write_text("episode,sr,spl,length,reward,episodes,checkpoint,best\n"
                                           "10,0.1,0.05,20,0,8,x,0\n20,0.3,0.1,18,0,8,x,1\n")
        if with_checkpoint:
            save_checkpoint(wd / "checkpoints", {
                "model_name": "mjolnir-o", "model_state": model.state_dict(), "optimizer_state": None,
                "episodes": 20, "frames": 400, "config": {}, "model_inputs": inputs,
                "observation": {"types": list(types), "word_vectors": wv}, "validation": None,
            })
        else:
            (wd / "checkpoints").mkdir()
    return build.artifact
