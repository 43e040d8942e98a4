"""Vision units: ResNet-18 layout and checkpoint loading, the renderer's pixels, the visual models, SAVN HDF5."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from _vision_fakes import fake_torchvision_state, torchvision_resnet18_layout
from kgtool.agents.base import ObsBatch
from kgtool.errors import KgtoolError
from kgtool.scenes.model import Scene, SceneObject, make_object_id

torch.set_num_threads(1)


# ----------------------------------------------------------------------------------------------- ResNet-18
def test_resnet18_matches_torchvision_layout_and_parameter_count():
    from kgtool.vision.resnet import ResNet18

    model = ResNet18()
    mine = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    assert mine == torchvision_resnet18_layout()
    assert sum(p.numel() for p in model.parameters()) == 11_689_512  # torchvision's resnet18


def test_feature_map_shape_at_224_and_other_sizes():
    from kgtool.vision.resnet import ResNet18

    model = ResNet18(num_classes=5).eval()
    with torch.no_grad():
        assert model.feature_map(torch.zeros(1, 3, 224, 224)).shape == (1, 512, 7, 7)
        assert model.feature_map(torch.zeros(2, 3, 64, 64)).shape == (2, 512, 2, 2)
        assert model(torch.zeros(2, 3, 64, 64)).shape == (2, 5)


@pytest.mark.parametrize("wrap", ["plain", "state_dict", "module", "both"])
def test_torchvision_checkpoint_loads_strictly(tmp_path, wrap):
    from kgtool.vision.resnet import load_resnet18_state_dict

    state = fake_torchvision_state()
    obj: object = state
    if wrap in ("module", "both"):
        obj = {f"module.{k}": v for k, v in state.items()}
    if wrap in ("state_dict", "both"):
        obj = {"state_dict": obj, "epoch": 90}
    path = tmp_path / "resnet18.pth"
    torch.save(obj, path)
    model = load_resnet18_state_dict(path)
    assert model.num_classes == 1000
    assert torch.equal(model.layer3[0].downsample[0].weight, state["layer3.0.downsample.0.weight"])
    assert torch.equal(model.bn1.running_var, state["bn1.running_var"])
    assert torch.equal(model.fc.bias, state["fc.bias"])


def test_checkpoint_without_num_batches_tracked_loads(tmp_path):
    """The original torchvision model-zoo file predates num_batches_tracked."""
    from kgtool.vision.resnet import load_resnet18_state_dict

    state = {k: v for k, v in fake_torchvision_state().items() if not k.endswith("num_batches_tracked")}
    torch.save(state, tmp_path / "old.pth")
    assert torch.equal(load_resnet18_state_dict(tmp_path / "old.pth").conv1.weight, state["conv1.weight"])


def test_not_a_resnet18_state_dict(tmp_path):
    from kgtool.vision.resnet import load_resnet18_state_dict

    state = fake_torchvision_state()
    cases = {
        "missing": {k: v for k, v in state.items() if not k.startswith("layer4.1")},
        "extra": {**state, "layer4.2.conv1.weight": torch.zeros(512, 512, 3, 3)},  # a ResNet-34-like block
        "shape": {**state, "layer1.0.conv1.weight": torch.zeros(64, 64, 1, 1)},
        "tensor": {"weights": [1, 2, 3]},
    }
    for name, obj in cases.items():
        path = tmp_path / f"{name}.pth"
        torch.save(obj, path)
        with pytest.raises(KgtoolError, match=r"not a ResNet-18 state dict"):
            load_resnet18_state_dict(path)
    (tmp_path / "text.pth").write_text("hello")
    with pytest.raises(KgtoolError, match=r"text\.pth: not a readable torch checkpoint"):
        load_resnet18_state_dict(tmp_path / "text.pth")
    with pytest.raises(KgtoolError, match="not found"):
        load_resnet18_state_dict(tmp_path / "absent.pth")


# ----------------------------------------------------------------------------------------------- renderer
def _box(t, center, size):
    return SceneObject(make_object_id(t, center), t, tuple(center), tuple(size))


def _room(objects, extras=None):
    reach = np.array([[x, z] for x in (-0.5, -0.25, 0.0, 0.25, 0.5) for z in (-0.5, -0.25, 0.0, 0.25, 0.5)])
    return Scene(1, "kitchen", reach, tuple(objects), extras=extras or {})


def test_renderer_pixels_hand_computed():
    """A 0.5 m square at 1.95 m straight ahead, 100 px, fov 90 (focal 50 px): u in 50 +- 50*0.25/1.95 =
    [43.59, 56.41], so pixel columns (and rows) 44..55 are the box; a mug in front of its lower-left corner
    hides it there; the top row is ceiling, the bottom row floor."""
    from kgtool.vision.render import FACE_SHADE, Pose, Renderer, type_colour

    near = _box("Television", (0.0, 1.5, 2.0), (0.5, 0.5, 0.1))
    mug = _box("Mug", (-0.1, 1.4, 1.0), (0.1, 0.1, 0.1))
    r = Renderer(_room([near, mug]), resolution=100, fov=90.0, camera_y=1.5)
    frame, ids = r.render(Pose(0.0, 0.0, 0.0, 0.0, 1.5), return_ids=True)
    tv = ids == 0
    rows, cols = np.nonzero(tv | (ids == 1))
    assert (cols.min(), cols.max(), rows.min(), rows.max()) == (42, 55, 44, 57)
    # the mug, 0.5 m in front: front face u = 50 + 50 x / 0.95 for x in [-0.15, -0.05] -> [42.1, 47.4]; its
    # right side (x = -0.05, z up to 1.05) reaches u = 50 - 2.5 / 1.05 = 47.6 -> columns 42..47. Front face
    # v = 50 - 50 (y - 1.5) / 0.95 for y in [1.35, 1.45] -> [52.6, 57.9]; its top (y = 1.45, z up to 1.05)
    # starts at v = 50 + 2.5 / 1.05 = 52.4 -> rows 52..57.
    mr, mc = np.nonzero(ids == 1)
    assert (mc.min(), mc.max(), mr.min(), mr.max()) == (42, 47, 52, 57)
    assert tv[44:52, 44:56].all() and tv[44:56, 48:56].all()
    assert not tv[52:56, 44:48].any()  # hidden behind the mug
    assert (ids[0] == -1).all() and (ids[-1] == -1).all()
    # colour of the TV's front face (-z face, shade FACE_SHADE[4]) with the distance falloff at the centre pixel
    d = 1.95 * np.linalg.norm([0.5 / 50, 0.5 / 50, 1.0])  # centre pixel (50, 50)'s ray, 1.95 m deep
    expected = np.clip(type_colour("Television") * FACE_SHADE[4] / (1 + 0.06 * d), 0, 1) * 255
    assert np.abs(frame[50, 50].astype(float) - expected).max() <= 1.0
    # floor below, ceiling above: the floor is darker than the ceiling
    assert frame[-1].mean() < frame[0].mean()


def test_rendered_objects_lie_in_the_simulators_visible_boxes():
    """What is drawn is what is visible: every object the World reports visible from a state is drawn, inside
    its reported box (the same camera); closed-container contents are not drawn."""
    from kgtool.sim.world import SimConfig, World
    from kgtool.vision.render import Renderer

    objs = [
        _box("Fridge", (0.9, 0.9, 0.9), (0.6, 1.8, 0.6)),
        _box("Apple", (0.9, 0.9, 0.9), (0.1, 0.1, 0.1)),  # inside the fridge: hidden
        _box("Mug", (-0.9, 0.8, 0.0), (0.12, 0.12, 0.12)),
        _box("CounterTop", (-0.9, 0.4, 0.0), (0.5, 0.8, 1.2)),
        _box("Window", (0.0, 1.4, 0.95), (0.8, 0.6, 0.04)),
    ]
    world = World(_room(objs), SimConfig(image_size=64))
    renderer = Renderer.for_world(world, 64)
    checked = 0
    for s in range(0, world.n_states, 3):
        _, ids = renderer.render(renderer.pose_of_state(world, s), return_ids=True)
        assert not (ids == 1).any()
        for obj, (x1, y1, x2, y2) in world.visible(s):
            k = objs.index(obj)
            if obj.type == "Window":
                continue  # see-through: tinted, never in the id buffer
            rr, cc = np.nonzero(ids == k)
            if len(rr) == 0:
                continue  # visible through a sliver narrower than a pixel centre
            assert cc.min() >= np.floor(x1) and cc.max() <= np.ceil(x2)
            assert rr.min() >= np.floor(y1) and rr.max() <= np.ceil(y2)
            checked += 1
    assert checked > 20


def test_renderer_rejects_tiny_resolution():
    from kgtool.vision.render import Renderer

    with pytest.raises(KgtoolError, match="below the renderer's minimum"):
        Renderer(_room([]), resolution=4)


# ----------------------------------------------------------------------------------------------- models
V, D = 12, 8


def _inputs():
    rng = np.random.default_rng(0)
    adj = (rng.random((V, V)) < 0.3).astype(np.int64)
    wv = rng.standard_normal((V, D)).astype(np.float32)
    head = {"weight": rng.standard_normal((V, 512)).astype(np.float32), "bias": np.zeros(V, np.float32),
            "activation": "sigmoid"}
    return dict(types=tuple(f"T{i}" for i in range(V)), adjacency=adj, adjacency_weighted=adj * 3,
                word_vectors=wv, train_adjacency=False, class_head=head)


def _obs(b=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return ObsBatch(context=torch.rand(b, V, 5, generator=g), target=torch.tensor([0, 3, 7][:b]),
                    prev_action=torch.tensor([6, 0, 2][:b]), features=torch.rand(b, 512, 7, 7, generator=g))


@pytest.mark.parametrize("name", ["baseline", "mjolnir-r", "scene-priors"])
def test_visual_models_forward_shapes_and_registry(name):
    from kgtool.agents.registry import make_model, model_spec

    spec = model_spec(name)
    assert spec.needs_features and spec.trainable
    model = make_model(name, **_inputs())
    obs = _obs()
    logits, value, (h, c) = model(obs, model.initial_state(3))
    assert logits.shape == (3, 6) and value.shape == (3, 1) and h.shape == (3, 512) and c.shape == (3, 512)
    (logits.sum() + value.sum()).backward()
    img = model.embed.image.weight.grad
    assert img is not None and img.abs().sum() > 0
    # the LSTM input width is the paper's: 3136 (+ 512 graph or scene-prior embedding)
    assert model.lstm.input_size == {"baseline": 3136, "mjolnir-r": 3648, "scene-priors": 3648}[name]
    with pytest.raises(ValueError, match="features"):
        model(ObsBatch(obs.context, obs.target, obs.prev_action, None), None)


def test_mjolnir_r_reuses_mjolnir_o_graph_stream():
    from kgtool.agents.mjolnir import MjolnirO
    from kgtool.agents.registry import make_model

    inputs = _inputs()
    model = make_model("mjolnir-r", **inputs).eval()
    assert isinstance(model.graph_stream.net, MjolnirO)
    ref = MjolnirO(inputs["adjacency"], inputs["word_vectors"]).eval()
    ref.load_state_dict(model.graph_stream.net.state_dict(), strict=False)
    obs = _obs()
    with torch.no_grad():
        assert torch.allclose(model.graph_stream(obs), ref.graph_embedding(obs.context), atol=1e-6)
        with model.rollout_cache():
            a = model(obs, None)[0]
        assert torch.allclose(a, model(obs, None)[0], atol=1e-6)


def test_scene_priors_class_scores_and_gcn():
    """Class scores = activation(fc(global average pool)); layer 1's factorised form equals the plain one."""
    from kgtool.agents.registry import make_model

    inputs = _inputs()
    model = make_model("scene-priors", **inputs).eval()
    gcn = model.gcn
    f = _obs().features
    expect = torch.sigmoid(f.mean(dim=(2, 3)) @ torch.from_numpy(inputs["class_head"]["weight"]).T)
    assert torch.allclose(gcn.class_scores(f), expect, atol=1e-5)
    # plain first layer: A [cls ⊕ words] W
    with torch.no_grad():
        cls = torch.relu(gcn.embed_scores(gcn.class_scores(f)))
        words = torch.relu(gcn.embed_words(gcn.word_vectors))
        x = torch.cat([cls[:, None, :].expand(-1, V, -1), words[None].expand(3, -1, -1)], dim=-1)
        h_plain = torch.relu(torch.matmul(gcn.adjacency, x @ gcn.gc1.weight.T) + gcn.gc1.bias)
        h = torch.relu(torch.matmul(gcn.adjacency, gcn.gc2(h_plain)))
        out_plain = torch.relu(gcn.mapping(torch.matmul(gcn.adjacency, gcn.gc3(h)).squeeze(-1)))
        assert torch.allclose(gcn(f), out_plain, atol=1e-4)


def test_scene_priors_needs_the_class_head():
    from kgtool.agents.registry import make_model

    inputs = _inputs()
    inputs.pop("class_head")
    with pytest.raises(KgtoolError, match="class head"):
        make_model("scene-priors", **inputs)


def test_visual_models_learn_a_supervised_signal():
    """A few steps of gradient descent move each model's policy towards an action chosen by the features."""
    from kgtool.agents.registry import make_model

    torch.manual_seed(0)
    for name in ("baseline", "mjolnir-r", "scene-priors"):
        model = make_model(name, **_inputs(), dropout=0.0, hidden_size=32)
        opt = torch.optim.Adam(model.parameters(), lr=3e-3)
        obs = _obs()
        want = torch.tensor([0, 1, 2])
        first = None
        for _ in range(15):
            loss = torch.nn.functional.cross_entropy(model(obs, None)[0], want)
            first = float(loss.detach()) if first is None else first
            opt.zero_grad()
            loss.backward()
            opt.step()
        assert float(loss.detach()) < first * 0.8, name


# ----------------------------------------------------------------------------------------------- SAVN HDF5
def test_savn_feature_file_round_trip_and_key_check(tmp_path):
    from kgtool.vision.savn_io import SavnFeatureFile, SavnWriter, read_savn

    states = ["0.00|0.00|0|0", "0.00|0.00|45|0", "0.25|0.00|0|0"]
    maps = np.arange(3 * 512 * 49, dtype=np.float32).reshape(3, 512, 7, 7)
    path = tmp_path / "resnet18_featuremap.hdf5"
    with SavnWriter(path, (512, 7, 7), "float32") as w:
        w.write(states, maps)
    import h5py

    with h5py.File(path) as h5:  # SAVN's layout: one (512, 7, 7) float32 dataset per state key
        assert sorted(h5.keys()) == sorted(states) and h5[states[1]].shape == (512, 7, 7)
        assert h5[states[1]].dtype == np.float32
    keys, back = read_savn(path, states, (512, 7, 7))
    assert keys == states and np.array_equal(back, maps)
    wf = SavnFeatureFile(path, states)
    assert torch.equal(wf[[2, 0]], torch.from_numpy(maps[[2, 0]]))
    assert np.array_equal(SavnFeatureFile(path, states, preload=True).numpy([1]), maps[[1]])
    with pytest.raises(KgtoolError, match=r"state keys do not match the scene's states \(1 of the scene's 4"):
        SavnFeatureFile(path, states + ["0.50|0.00|0|0"])
    with pytest.raises(KgtoolError, match="1 keys that are not states"):
        SavnFeatureFile(path, states[:2])
    (tmp_path / "bad.hdf5").write_text("not hdf5")
    with pytest.raises(KgtoolError, match="not a readable HDF5"):
        SavnFeatureFile(tmp_path / "bad.hdf5", states)
