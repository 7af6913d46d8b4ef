"""The localizer MLP of seed 000: blocks of [FC -> BN -> ReLU] x 2 + max over groups of 4.

BN has no learned scale/shift, eps 1e-4, running-average decay 0.99 (reference code)."""

from __future__ import annotations

import torch
from torch import nn

INPUT_TRANSFORMS = ("none", "log", "sqrt")


class _Block(nn.Module):
    def __init__(self, in_features: int, width: int, group: int):
        super().__init__()
        self.layers = nn.Sequential(
            nn.Linear(in_features, width),
            nn.BatchNorm1d(width, eps=1e-4, momentum=0.01, affine=False),
            nn.ReLU(),
            nn.Linear(width, width),
            nn.BatchNorm1d(width, eps=1e-4, momentum=0.01, affine=False),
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
        input_transform: str = "none",
    ):
        super().__init__()
        if width % group:
            raise ValueError("width must be a multiple of the max-out group")
        if input_transform not in INPUT_TRANSFORMS:
            raise ValueError(f"unknown input transform {input_transform!r}")
        self.input_transform = input_transform
        layers, features = [], channels
        for _ in range(blocks):
            layers.append(_Block(features, width, group))
            features = width // group
        self.blocks = nn.Sequential(*layers)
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
