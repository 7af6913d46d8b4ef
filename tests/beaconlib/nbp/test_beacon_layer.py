from __future__ import annotations

import pytest
import torch

from beaconlib.nbp.beacon_layer import BeaconLayer, expected_beacon_fraction


def test_softmax_layer_and_hard_argmax():
    layer = BeaconLayer(5, 3, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        layer.logits.copy_(torch.tensor([[5, 0, 0, 0], [0, 5, 0, 0], [0, 0, 0, 5], [5, 0, 0, 0], [0, 0, 5, 0.0]]))
    soft, probs = layer(1.0, hard=False)
    assert soft.shape == (5, 3) and torch.allclose(probs.sum(-1), torch.ones(5))
    hard, _ = layer(1.0, hard=True)
    assert hard.tolist() == [[0, 0, 0], [1, 0, 0], [0, 0, 1], [0, 0, 0], [0, 1, 0]]
    assert layer.beacon_sites().tolist() == [1, 2, 4]
    # larger alpha -> peakier distributions
    assert layer.mean_entropy(100.0) < layer.mean_entropy(1.0)
    assert expected_beacon_fraction(probs).item() == pytest.approx(1 - probs[:, 0].mean().item())


@pytest.mark.parametrize("relaxation", ["gumbel-softmax", "straight-through"])
def test_relaxations_pass_gradients(relaxation):
    layer = BeaconLayer(10, 4, relaxation=relaxation, generator=torch.Generator().manual_seed(1))
    soft, _ = layer(2.0, hard=False, generator=torch.Generator().manual_seed(2))
    if relaxation == "straight-through":
        assert set(soft.detach().flatten().round(decimals=5).tolist()) <= {0.0, 1.0}  # hard forward
    (soft * torch.arange(4.0)).sum().backward()
    assert layer.logits.grad.abs().sum() > 0


def test_budget_places_exactly_k_beacons():
    layer = BeaconLayer(50, 4, budget=7, init_std=1.0, generator=torch.Generator().manual_seed(3))
    soft, _ = layer(1.0, hard=False)
    assert int((soft.detach().sum(-1) > 0.5).sum()) == 7
    assert len(layer.beacon_sites()) == 7
    soft.sum().backward()
    assert layer.logits.grad.abs().sum() > 0
