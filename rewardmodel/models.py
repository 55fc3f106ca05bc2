"""The model registry: the study's light CNN and three torchvision baselines.

Every model takes normalised frame stacks ``float32 [B, K, H, W]`` (K stacked single-channel
segmentation frames, channels = time; see :mod:`rewardmodel.data`) and returns one logit per
stack, ``[B]``; ``sigmoid(logit)`` is the probability of a high ERP. Train with
``BCEWithLogitsLoss``.

=============  =====================================================================
name           model
=============  =====================================================================
``light``      three conv layers (ReLU) + global average pooling + one linear readout
``resnet18``   :func:`torchvision.models.resnet18`
``swin_t``     :func:`torchvision.models.swin_t`
``convnext_t`` :func:`torchvision.models.convnext_tiny`
=============  =====================================================================

The torchvision models are built with ``weights=None`` (trained from scratch: no pretrained
weights can be downloaded in the study's setting), their first convolution replaced by one
with ``K`` input channels (one per stacked frame) and their classifier by a single logit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn


class LightCNN(nn.Module):
    """The study's cognitive reward model: three convolutions and an average pooling layer.

    ``conv(K->16, 5x5, stride 2) - ReLU - conv(16->32, 3x3, stride 2) - ReLU -
    conv(32->32, 3x3, stride 2) - ReLU - global average pool - linear(32->1)``: about 15 k
    parameters, 2.8 M multiply-adds for a 3x45x80 stack. Global pooling makes it independent
    of the frame size (the checkpoint metadata pins the size it was trained on).

    Parameters
    ----------
    n_frames : int
        Stacked frames ``K`` (input channels).
    width : int
        Channels of the first conv layer (the others have twice as many).
    """

    def __init__(self, n_frames: int = 3, width: int = 16) -> None:
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(n_frames, width, kernel_size=5, stride=2, padding=2),
            nn.ReLU(inplace=True),
            nn.Conv2d(width, 2 * width, kernel_size=3, stride=2, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(2 * width, 2 * width, kernel_size=3, stride=2, padding=1),
            nn.ReLU(inplace=True),
            nn.AdaptiveAvgPool2d(1),
        )
        self.readout = nn.Linear(2 * width, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits ``[B]`` of normalised stacks ``[B, K, H, W]``."""
        return self.readout(torch.flatten(self.features(x), 1)).squeeze(-1)


class _SingleLogit(nn.Module):
    """A torchvision classifier with one output, returned as ``[B]``."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


def _conv_like(conv: nn.Conv2d, in_channels: int) -> nn.Conv2d:
    """A freshly initialised copy of ``conv`` with ``in_channels`` inputs."""
    return nn.Conv2d(
        in_channels,
        conv.out_channels,
        kernel_size=conv.kernel_size,
        stride=conv.stride,
        padding=conv.padding,
        bias=conv.bias is not None,
    )


def _resnet18(n_frames: int) -> nn.Module:
    from torchvision.models import resnet18

    net = resnet18(weights=None, num_classes=1)
    net.conv1 = _conv_like(net.conv1, n_frames)
    return _SingleLogit(net)


def _swin_t(n_frames: int) -> nn.Module:
    from torchvision.models import swin_t

    net = swin_t(weights=None, num_classes=1)
    net.features[0][0] = _conv_like(net.features[0][0], n_frames)
    return _SingleLogit(net)


def _convnext_t(n_frames: int) -> nn.Module:
    from torchvision.models import convnext_tiny

    net = convnext_tiny(weights=None, num_classes=1)
    net.features[0][0] = _conv_like(net.features[0][0], n_frames)
    return _SingleLogit(net)


@dataclass(frozen=True)
class ModelSpec:
    """One entry of the registry: how to build a model and what to call it in tables."""

    name: str
    label: str
    build: Callable[[int], nn.Module]
    description: str


MODELS: dict[str, ModelSpec] = {
    spec.name: spec
    for spec in (
        ModelSpec("light", "Light CNN (ours)", lambda k: LightCNN(k),
                  "3 conv + average pooling (the study's model)"),
        ModelSpec("resnet18", "ResNet-18", _resnet18, "torchvision resnet18, from scratch"),
        ModelSpec("swin_t", "Swin-T", _swin_t, "torchvision swin_t, from scratch"),
        ModelSpec("convnext_t", "ConvNeXt-T", _convnext_t,
                  "torchvision convnext_tiny, from scratch"),
    )
}  # fmt: skip
MODEL_NAMES = tuple(MODELS)


def parse_models(text: str | list[str] | tuple[str, ...]) -> list[str]:
    """``"light,resnet18"`` (or a list) -> checked model names, in order, without repeats."""
    names = text.split(",") if isinstance(text, str) else list(text)
    names = [n.strip() for n in names if n.strip()]
    if not names:
        raise ValueError(f"--models names no model: choose from {', '.join(MODEL_NAMES)}")
    unknown = [n for n in names if n not in MODELS]
    if unknown:
        raise ValueError(
            f"unknown model(s) {', '.join(unknown)} in --models: choose from "
            f"{', '.join(MODEL_NAMES)}"
        )
    return list(dict.fromkeys(names))


def build_model(name: str, n_frames: int = 3) -> nn.Module:
    """A new, randomly initialised model of the registry (seed torch first for determinism).

    Parameters
    ----------
    name : str
        One of :data:`MODEL_NAMES`.
    n_frames : int
        Stacked frames ``K`` (input channels).

    Returns
    -------
    torch.nn.Module
        Maps ``float32 [B, K, H, W]`` to logits ``[B]``.
    """
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}: choose from {', '.join(MODEL_NAMES)}")
    return MODELS[name].build(int(n_frames))


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
