"""Stand-ins for torchvision's ResNet-18 checkpoint (tests never download weights): its state-dict layout typed
from the architecture, and random weights in that layout."""

from __future__ import annotations

import torch


def torchvision_resnet18_layout(num_classes: int = 1000) -> dict[str, tuple[int, ...]]:
    """torchvision's resnet18 state-dict keys and shapes, typed from the architecture (not from kgtool)."""
    keys = {"conv1.weight": (64, 3, 7, 7)}
    bn = lambda p, c: {f"{p}.{n}": ((c,) if n != "num_batches_tracked" else ())  # noqa: E731
                       for n in ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")}
    keys.update(bn("bn1", 64))
    spec = {"layer1": (64, 64), "layer2": (64, 128), "layer3": (128, 256), "layer4": (256, 512)}
    for layer, (cin, cout) in spec.items():
        keys[f"{layer}.0.conv1.weight"] = (cout, cin, 3, 3)
        keys.update(bn(f"{layer}.0.bn1", cout))
        keys[f"{layer}.0.conv2.weight"] = (cout, cout, 3, 3)
        keys.update(bn(f"{layer}.0.bn2", cout))
        if layer != "layer1":
            keys[f"{layer}.0.downsample.0.weight"] = (cout, cin, 1, 1)
            keys.update(bn(f"{layer}.0.downsample.1", cout))
        keys[f"{layer}.1.conv1.weight"] = (cout, cout, 3, 3)
        keys.update(bn(f"{layer}.1.bn1", cout))
        keys[f"{layer}.1.conv2.weight"] = (cout, cout, 3, 3)
        keys.update(bn(f"{layer}.1.bn2", cout))
    keys["fc.weight"] = (num_classes, 512)
    keys["fc.bias"] = (num_classes,)
    return keys


def fake_torchvision_state(num_classes: int = 1000, seed: int = 0) -> dict[str, torch.Tensor]:
    """Random weights (seeded) in torchvision's resnet18 layout, as its checkpoints hold them."""
    g = torch.Generator().manual_seed(seed)
    out = {}
    for k, shape in torchvision_resnet18_layout(num_classes).items():
        if k.endswith("num_batches_tracked"):
            out[k] = torch.tensor(7, dtype=torch.int64)
        elif k.endswith("running_var"):
            out[k] = torch.rand(shape, generator=g) + 0.5
        else:
            out[k] = torch.randn(shape, generator=g) * 0.05
    return out


def build_tiny_features(store, tmp_path, scenes="tiny"):
    """Features at 32 pixels for a stored scene set, from random ResNet-18 weights (a checkpoint under
    ``tmp_path``); the features artifact."""
    from kgtool.vision.features import FeaturesConfig, build_features

    ckpt = tmp_path / "r18.pth"
    if not ckpt.is_file():
        torch.save(fake_torchvision_state(), ckpt)
    return build_features(store, FeaturesConfig(resolution=32, input_size=32), scenes_ref=scenes,
                          resnet_weights=ckpt, show_progress=False).artifact
