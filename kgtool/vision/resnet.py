"""ResNet-18 in plain torch, with torchvision's parameter names and shapes.

The module tree (``conv1``, ``bn1``, ``layer1.0.conv1``, ..., ``layer2.0.downsample.0``, ..., ``fc``) is
torchvision's ``resnet18`` exactly, so a torchvision-format checkpoint a user has on disk (for instance the
ImageNet ``resnet18-*.pth``) loads strictly with :func:`load_resnet18_state_dict`. torchvision itself is not
a dependency and nothing is ever downloaded.

``ResNet18.feature_map(x)`` is the final convolutional map (512 x 7 x 7 for a 224 x 224 input), the
``resnet18_featuremap`` of SAVN's offline data; ``forward(x)`` adds global average pooling and ``fc``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import torch
from torch import nn

from kgtool.errors import KgtoolError

#: (stage name, output channels, stride of its first block); two BasicBlocks per stage.
STAGES: tuple[tuple[str, int, int], ...] = (("layer1", 64, 1), ("layer2", 128, 2), ("layer3", 256, 2),
                                           ("layer4", 512, 2))
FEATURE_CHANNELS = 512
#: Total stride of the trunk: a frame smaller than this gives less than one image pixel per map cell.
TOTAL_STRIDE = 32
MIN_INPUT_SIZE = TOTAL_STRIDE
#: ImageNet normalisation every torchvision checkpoint was trained with (RGB, [0, 1] input).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with batch norm and an identity (or 1x1 projection) shortcut."""

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_ch != out_ch:
            self.downsample = nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False),
                                            nn.BatchNorm2d(out_ch))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet18(nn.Module):
    """torchvision's ``resnet18`` (BasicBlock, layers [2, 2, 2, 2]) with a ``num_classes``-way ``fc``."""

    def __init__(self, num_classes: int = 1000):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        in_ch = 64
        for name, out_ch, stride in STAGES:
            self.add_module(name, nn.Sequential(BasicBlock(in_ch, out_ch, stride), BasicBlock(out_ch, out_ch)))
            in_ch = out_ch
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Linear(FEATURE_CHANNELS, num_classes)
        for m in self.modules():  # torchvision's initialisation
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    @property
    def num_classes(self) -> int:
        return int(self.fc.out_features)

    def feature_map(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) normalised RGB -> (B, 512, ceil(H/32), ceil(W/32)) final conv map."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        for name, _, _ in STAGES:
            x = getattr(self, name)(x)
        return x

    def classify(self, fmap: torch.Tensor) -> torch.Tensor:
        """Class logits from a final conv map: global average pool, then ``fc``."""
        return self.fc(torch.flatten(self.avgpool(fmap), 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.classify(self.feature_map(x))


def expected_shapes(num_classes: int = 1000) -> dict[str, tuple[int, ...]]:
    """Every state-dict key of torchvision's resnet18 and its shape (``num_batches_tracked`` excluded)."""
    shapes: dict[str, tuple[int, ...]] = {"conv1.weight": (64, 3, 7, 7)}

    def bn(prefix: str, ch: int) -> None:
        for p in ("weight", "bias", "running_mean", "running_var"):
            shapes[f"{prefix}.{p}"] = (ch,)

    bn("bn1", 64)
    in_ch = 64
    for name, out_ch, stride in STAGES:
        for block in (0, 1):
            p = f"{name}.{block}"
            c_in = in_ch if block == 0 else out_ch
            shapes[f"{p}.conv1.weight"] = (out_ch, c_in, 3, 3)
            bn(f"{p}.bn1", out_ch)
            shapes[f"{p}.conv2.weight"] = (out_ch, out_ch, 3, 3)
            bn(f"{p}.bn2", out_ch)
            if block == 0 and (stride != 1 or c_in != out_ch):
                shapes[f"{p}.downsample.0.weight"] = (out_ch, c_in, 1, 1)
                bn(f"{p}.downsample.1", out_ch)
        in_ch = out_ch
    shapes["fc.weight"] = (num_classes, FEATURE_CHANNELS)
    shapes["fc.bias"] = (num_classes,)
    return shapes


def _unwrap(obj: Any, source: str) -> Mapping[str, Any]:
    """Find the state dict in a checkpoint: plain, ``{"state_dict": ...}``/``{"model": ...}``, ``module.``."""
    for _ in range(3):
        if isinstance(obj, Mapping) and not any(isinstance(v, torch.Tensor) for v in obj.values()):
            for key in ("state_dict", "model_state_dict", "model", "net"):
                if key in obj and isinstance(obj[key], Mapping):
                    obj = obj[key]
                    break
            else:
                break
        else:
            break
    if not isinstance(obj, Mapping):
        raise KgtoolError(f"{source}: not a ResNet-18 state dict (the checkpoint holds a {type(obj).__name__})")
    out: dict[str, Any] = {}
    for key, value in obj.items():
        k = str(key)
        for prefix in ("module.", "model.", "backbone.", "encoder."):
            while k.startswith(prefix):
                k = k[len(prefix):]
        out[k] = value
    return out


def check_resnet18_state_dict(state: Mapping[str, Any], source: str = "checkpoint") -> dict[str, torch.Tensor]:
    """Validate a torchvision-layout ResNet-18 state dict; returns it cleaned (tensors, no prefixes).

    Raises KgtoolError naming the first problem: missing keys, unexpected keys, wrong shapes.
    """
    state = _unwrap(state, source)
    fc = state.get("fc.weight")
    num_classes = int(fc.shape[0]) if isinstance(fc, torch.Tensor) and fc.dim() == 2 else 1000
    want = expected_shapes(num_classes)
    clean: dict[str, torch.Tensor] = {}
    unexpected = []
    for k, v in state.items():
        if k.endswith("num_batches_tracked"):
            continue
        if k not in want:
            unexpected.append(k)
            continue
        if not isinstance(v, torch.Tensor):
            raise KgtoolError(f"{source}: not a ResNet-18 state dict ({k} is a {type(v).__name__}, not a tensor)")
        if tuple(v.shape) != want[k]:
            raise KgtoolError(f"{source}: not a ResNet-18 state dict ({k} has shape {tuple(v.shape)}, "
                              f"ResNet-18 needs {want[k]})")
        clean[k] = v.float()
    missing = [k for k in want if k not in clean]
    if missing or unexpected:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing key(s), e.g. {', '.join(missing[:3])}")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected key(s), e.g. {', '.join(unexpected[:3])}")
        raise KgtoolError(f"{source}: not a ResNet-18 state dict ({'; '.join(parts)})")
    return clean


def load_resnet18_state_dict(path: Path | str) -> ResNet18:
    """Load a torchvision-format ResNet-18 checkpoint from disk (strictly) into a new :class:`ResNet18`."""
    path = Path(path)
    if not path.is_file():
        raise KgtoolError(f"{path}: ResNet-18 checkpoint not found")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # pickle, zip and format errors all mean "not a checkpoint"
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise KgtoolError(f"{path}: not a readable torch checkpoint ({msg[:160]})") from None
    state = check_resnet18_state_dict(obj, str(path))
    model = ResNet18(num_classes=int(state["fc.weight"].shape[0]))
    model.load_state_dict(state, strict=False)  # validated above; num_batches_tracked may be absent
    return model


def normalise(frames: torch.Tensor) -> torch.Tensor:
    """uint8 (B, H, W, 3) RGB frames -> float (B, 3, H, W), ImageNet mean/std normalised."""
    x = frames.permute(0, 3, 1, 2).float().div_(255.0)
    mean = torch.tensor(IMAGENET_MEAN, dtype=x.dtype).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=x.dtype).view(1, 3, 1, 1)
    return (x - mean) / std
