"""The learned beacon layer: logits per candidate site over (none, channel 1..C).

Relaxations (``placement.relaxation``):
- ``softmax-anneal`` (seed 000): softmax(alpha_t * logits), hard argmax late and at eval;
- ``gumbel-softmax``: softmax(alpha_t * (logits + Gumbel noise)), temperature 1 / alpha_t;
- ``straight-through``: the hard one-hot forward, the softmax gradient backward.
With ``budget`` = k the forward keeps exactly the k sites of largest beacon mass
(straight-through, so gradients still reach every site).
"""

from __future__ import annotations

import torch
from torch import nn

RELAXATIONS = ("softmax-anneal", "gumbel-softmax", "straight-through")


class BeaconLayer(nn.Module):
    def __init__(
        self,
        num_sites: int,
        channels: int,
        relaxation: str = "softmax-anneal",
        budget: int | None = None,
        init_std: float = 1e-3,
        init_none_bias: float = 0.0,
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        if relaxation not in RELAXATIONS:
            raise ValueError(f"unknown relaxation {relaxation!r}")
        self.channels = channels
        self.relaxation = relaxation
        self.budget = budget
        logits = torch.randn((num_sites, channels + 1), generator=generator) * init_std
        logits[:, 0] += init_none_bias
        self.logits = nn.Parameter(logits)

    def probabilities(self, alpha: float) -> torch.Tensor:
        """(L, C + 1) soft assignment at temperature 1 / alpha, column 0 = no beacon."""
        return torch.softmax(alpha * self.logits, dim=-1)

    def hard_assignment(self) -> torch.Tensor:
        """(L, C + 1) one-hot argmax (budget-limited when a budget is set)."""
        with torch.no_grad():
            return self._hard(self.logits)

    def _hard(self, scores: torch.Tensor) -> torch.Tensor:
        if self.budget is None:
            return nn.functional.one_hot(scores.argmax(-1), self.channels + 1).to(scores.dtype)
        best_channel = scores[:, 1:].argmax(-1) + 1
        mass = torch.logsumexp(scores[:, 1:], -1) - scores[:, 0]
        keep = torch.zeros(len(scores), dtype=torch.bool, device=scores.device)
        keep[mass.topk(min(self.budget, len(scores))).indices] = True
        choice = torch.where(keep, best_channel, torch.zeros_like(best_channel))
        return nn.functional.one_hot(choice, self.channels + 1).to(scores.dtype)

    def forward(self, alpha: float, hard: bool, generator: torch.Generator | None = None):
        """Returns (assignment over channels (L, C), probabilities (L, C + 1))."""
        probs = self.probabilities(alpha)
        if hard:
            return self.hard_assignment()[:, 1:], probs
        if self.relaxation == "gumbel-softmax":
            u = torch.rand(self.logits.shape, generator=generator, device=self.logits.device)
            gumbel = -torch.log(-torch.log(u.clamp(1e-10, 1 - 1e-10)))
            soft = torch.softmax(alpha * self.logits + gumbel, dim=-1)
        else:
            soft = probs
        if self.relaxation == "straight-through" or self.budget is not None:
            hard_sample = self._hard((soft + 1e-12).log().detach())
            soft = hard_sample - soft.detach() + soft
        return soft[:, 1:], probs

    def beacon_sites(self) -> torch.Tensor:
        """Indices of the sites that hold a beacon under the hard assignment."""
        return torch.nonzero(self.hard_assignment()[:, 0] == 0).flatten()

    def mean_entropy(self, alpha: float) -> float:
        with torch.no_grad():
            p = self.probabilities(alpha)
            return float(-(p * (p + 1e-12).log()).sum(-1).mean())


def expected_beacon_fraction(probs: torch.Tensor) -> torch.Tensor:
    """What the reference code penalises: mean over sites of (1 - p_none)."""
    return (1.0 - probs[:, 0]).mean()
