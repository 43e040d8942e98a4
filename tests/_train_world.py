"""A tiny kitchen built with numpy for the training tests: a real kgtool World over a hand-made Scene."""

from __future__ import annotations

import numpy as np

TYPES = ("CounterTop", "Mug", "Fridge", "Toaster", "Sink", "Bread", "Chair", "Window")


def tiny_scene(floorplan: int = 1, shift: float = 0.0):
    from kgtool.scenes.model import Scene, SceneObject, make_object_id

    xs = np.arange(0, 6) * 0.25
    zs = np.arange(0, 6) * 0.25
    reach = np.array([(x, z) for x in xs for z in zs])
    objs = []

    def add(t, c, s):
        objs.append(SceneObject(make_object_id(t, c), t, c, s))

    add("CounterTop", (1.9, 0.9, 0.6 + shift), (0.6, 0.05, 1.2))
    add("Mug", (1.9, 0.98, 0.4 + shift), (0.1, 0.1, 0.1))
    add("Fridge", (-0.6, 0.9, 1.0), (0.6, 1.8, 0.6))
    add("Toaster", (0.6, 0.9, 1.9), (0.2, 0.2, 0.2))
    add("Sink", (1.9, 0.9, 1.3), (0.4, 0.2, 0.4))
    add("Bread", (-0.5, 0.9, -0.5), (0.2, 0.1, 0.1))
    return Scene(floorplan, "kitchen", reach, tuple(objs))


def tiny_world(floorplan: int = 1, shift: float = 0.0):
    from kgtool.sim.world import World

    return World(tiny_scene(floorplan, shift))


def word_vectors(dim: int = 8, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((len(TYPES), dim)).astype(np.float32)


def adjacency() -> np.ndarray:
    a = np.zeros((len(TYPES), len(TYPES)), dtype=np.int64)
    idx = {t: i for i, t in enumerate(TYPES)}
    for s, o in [("Mug", "CounterTop"), ("Toaster", "CounterTop"), ("Bread", "CounterTop"), ("Mug", "Sink"),
                 ("CounterTop", "Fridge"), ("Chair", "Window")]:
        a[idx[s], idx[o]] = 1
    return a


def prob_table() -> np.ndarray:
    idx = {t: i for i, t in enumerate(TYPES)}
    t = np.zeros((len(TYPES), len(TYPES)))
    t[idx["Mug"], idx["CounterTop"]] = 0.6
    t[idx["Mug"], idx["Sink"]] = 0.4
    t[idx["Toaster"], idx["CounterTop"]] = 1.0
    return t


def tiny_inputs(targets=("Mug", "Toaster"), dim: int = 8):
    from kgtool.train.envs import prepare_world
    from kgtool.train.inputs import TrainingInputs
    from kgtool.vocab import DEFAULT_ROOMS

    train = [prepare_world(tiny_world(1), TYPES, "kitchen", 1, targets),
             prepare_world(tiny_world(2, 0.25), TYPES, "kitchen", 2, targets)]
    val = [prepare_world(tiny_world(17, 0.5), TYPES, "kitchen", 17, targets)]
    a = adjacency()
    return TrainingInputs(TYPES, a, a * 3, word_vectors(dim), (DEFAULT_ROOMS["kitchen"],), train, val,
                          {"kitchen": prob_table()}, [])


def tiny_store(root):
    """An artifact store with a tiny graph, embeddings, scene set (kitchens 1, 2, 17) and m/kitchen."""
    from kgtool.artifacts import ArtifactStore
    from kgtool.scenes.store import write_scene_set

    store = ArtifactStore(root)
    b = store.begin("graph", "default", params={"tiny": 1})
    with b as w:
        (w / "objects.txt").write_text("\n".join(TYPES) + "\n")
        np.save(w / "adjacency.npy", adjacency())
        np.save(w / "adjacency_weighted.npy", adjacency() * 7)
    b = store.begin("embeddings", "offline", params={"tiny": 1})
    with b as w:
        (w / "vocab.txt").write_text("\n".join(TYPES + ("Extra",)) + "\n")
        np.save(w / "embeddings.npy", np.vstack([word_vectors(), np.ones((1, 8), np.float32)]))
    b = store.begin("scenes", "tiny", params={"tiny": 1})
    with b as w:
        write_scene_set(w, [tiny_scene(1), tiny_scene(2, 0.25), tiny_scene(17, 0.5)])
    b = store.begin("m", "kitchen", params={"tiny": 1})
    with b as w:
        parents = ["CounterTop", "Sink"]
        targets = ["Mug", "Toaster"]
        values = np.array([[0.6, 0.4], [1.0, 0.0]])
        lines = ["," + ",".join(parents)] + [t + "," + ",".join(f"{v:g}" for v in row) for t,
                                             row in zip(targets, values)]
        (w / "M.csv").write_text("\n".join(lines) + "\n")
        np.save(w / "M.npy", values)
    return store


def tiny_config(**kw):
    """A TrainConfig of a few seconds on the tiny inputs (one worker, 48 episodes); ``kw`` overrides fields."""
    from kgtool.train.config import TrainConfig

    base = dict(model="mjolnir-o", episodes=48, workers=1, hidden_size=16, envs_per_worker=8, checkpoint_every=24,
                val_episodes_per_room=4, val_max_steps=10, lr=1e-3, keep_checkpoints=2)
    base.update(kw)
    return TrainConfig(**base)

