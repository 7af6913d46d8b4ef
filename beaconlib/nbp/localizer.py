"""The localizer MLP of seed 000: blocks of [FC -> BN -> ReLU] x 2 + max over groups of 4.

BN has no learned scale, eps 1e-4, running-average decay 0.99 (reference code). Two layer
styles (``inference.layers``):

- ``reference``: as the authors' code. The matmul has no bias; a learned bias is added
  after BN as sqrt(2) b (so with SGD the shift learns at twice the learning rate), then
  ReLU; the last FC -> 2 is x W + sqrt(2) b. Weights start uniform in +-sqrt(3 / n_in),
  biases at 0.
- ``bias-before-bn``: ``nn.Linear`` (with its bias) before a BN without affine, where the
  batch mean cancels that bias, so no learned shift reaches a ReLU; PyTorch's default
  initialisation. What the project used before the reference form was read off the code;
  kept where it measures better (see the presets)."""

from __future__ import annotations

import math

import torch
from torch import nn

INPUT_TRANSFORMS = ("none", "log", "sqrt")
LAYER_STYLES = ("bias-before-bn", "reference")
SQRT2 = math.sqrt(2.0)


class Shift(nn.Module):
    """A learned bias stored as ``b`` and added as sqrt(2) b (the reference code's
    parameterisation: with SGD the shift moves at twice the learning rate)."""

    def __init__(self, width: int):
        super().__init__()
        self.bias = nn.Parameter(torch.zeros(width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + SQRT2 * self.bias


def _reference_linear(in_features: int, out_features: int) -> nn.Linear:
    """No bias; weights uniform in +-sqrt(3 / n_in) (unit-variance outputs for unit inputs)."""
    layer = nn.Linear(in_features, out_features, bias=False)
    bound = math.sqrt(3.0 / in_features)
    nn.init.uniform_(layer.weight, -bound, bound)
    return layer


def _bn(width: int) -> nn.BatchNorm1d:
    return nn.BatchNorm1d(width, eps=1e-4, momentum=0.01, affine=False)


class _Block(nn.Module):
    def __init__(self, in_features: int, width: int, group: int, layers: str = "bias-before-bn"):
        super().__init__()
        if layers == "reference":
            self.layers = nn.Sequential(
                _reference_linear(in_features, width), _bn(width), Shift(width), nn.ReLU(),
                _reference_linear(width, width), _bn(width), Shift(width),
            )
        else:
            self.layers = nn.Sequential(
                nn.Linear(in_features, width), _bn(width), nn.ReLU(), nn.Linear(width, width), _bn(width),
            )
        self.group = group

    def forward(self, x):
        # max(relu(y)) == relu(max(y)) (relu is monotone), so the last ReLU runs on the
        # 4x smaller max-out output; the gradient is the same (zeros get none either way)
        y = self.layers(x)
        return torch.relu(y.view(len(y), -1, self.group).max(-1).values)


class Localizer(nn.Module):
    """Maps (N, C) channel powers to (N, 2) positions."""

    def __init__(
        self, channels: int, width: int = 1024, blocks: int = 6, group: int = 4,
        input_transform: str = "none", layers: str = "bias-before-bn",
    ):
        super().__init__()
        if width % group:
            raise ValueError("width must be a multiple of the max-out group")
        if input_transform not in INPUT_TRANSFORMS:
            raise ValueError(f"unknown input transform {input_transform!r}")
        if layers not in LAYER_STYLES:
            raise ValueError(f"unknown layer style {layers!r}")
        self.input_transform, self.layer_style = input_transform, layers
        stack, features = [], channels
        for _ in range(blocks):
            stack.append(_Block(features, width, group, layers))
            features = width // group
        self.blocks = nn.Sequential(*stack)
        if layers == "reference":
            self.head = nn.Sequential(_reference_linear(features, 2), Shift(2))
        else:
            self.head = nn.Linear(features, 2)

    def transform(self, powers: torch.Tensor) -> torch.Tensor:
        if self.input_transform == "log":
            return torch.log(powers + 1e-6)
        if self.input_transform == "sqrt":
            return torch.sqrt(powers + 1e-12)
        return powers

    def forward(self, powers: torch.Tensor) -> torch.Tensor:
        return self.head(self.blocks(self.transform(powers)))

    def flops_per_sample(self) -> int:
        """Multiply-adds x 2 of one forward pass (for GFLOP/s figures)."""
        return 2 * sum(m.in_features * m.out_features for m in self.modules() if isinstance(m, nn.Linear))
