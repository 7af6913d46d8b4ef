from __future__ import annotations

import math

import pytest
import torch

from beaconlib.nbp.localizer import Localizer, Shift
from beaconlib.specs import parse_spec


def test_paper_localizer_architecture():
    net = Localizer(8, width=1024, blocks=6)
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert len(linears) == 13
    assert linears[0].in_features == 8 and linears[1].in_features == 1024
    assert linears[2].in_features == 256 and linears[-1].out_features == 2
    bns = [m for m in net.modules() if isinstance(m, torch.nn.BatchNorm1d)]
    assert all(not b.affine and b.eps == 1e-4 and b.momentum == pytest.approx(0.01) for b in bns)
    assert net(torch.rand(4, 8)).shape == (4, 2)


def test_reference_layers_have_no_bias_before_bn_and_a_shift_after_it():
    torch.manual_seed(0)
    net = Localizer(8, width=64, blocks=2, layers="reference")
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert len(linears) == 5 and all(m.bias is None for m in linears)
    for m in linears:  # uniform in +-sqrt(3 / n_in)
        bound = math.sqrt(3 / m.in_features)
        assert m.weight.abs().max() <= bound and m.weight.abs().max() > 0.9 * bound
    shifts = [m for m in net.modules() if isinstance(m, Shift)]
    assert [len(s.bias) for s in shifts] == [64, 64, 64, 64, 2] and all((s.bias == 0).all() for s in shifts)
    # each Shift sits right after a BN (and before the ReLU / the max-out)
    for block in net.blocks:
        kinds = [type(m).__name__ for m in block.layers]
        assert kinds == ["Linear", "BatchNorm1d", "Shift", "ReLU", "Linear", "BatchNorm1d", "Shift"]


def train_to_an_offset(net: Localizer, steps: int = 40) -> None:
    """A few SGD steps towards a constant target."""
    opt = torch.optim.SGD(net.parameters(), lr=0.05)
    x = torch.rand(256, 8, generator=torch.Generator().manual_seed(1))
    for _ in range(steps):
        opt.zero_grad()
        ((net(x) - torch.tensor([0.3, -0.2])) ** 2).mean().backward()
        opt.step()


def test_a_shift_after_bn_is_learned_where_a_bias_before_bn_is_not():
    torch.manual_seed(0)
    reference = Localizer(8, width=16, blocks=1, layers="reference")
    train_to_an_offset(reference)
    assert reference.blocks[0].layers[2].bias.abs().max() > 0  # the shift before the first ReLU moved
    torch.manual_seed(0)
    plain = Localizer(8, width=16, blocks=1, layers="bias-before-bn")
    before = plain.blocks[0].layers[0].bias.detach().clone()
    train_to_an_offset(plain)
    # BN subtracts the batch mean: the Linear's bias gets no gradient and never moves
    assert torch.allclose(plain.blocks[0].layers[0].bias, before, atol=1e-6)


def test_the_shift_learns_at_twice_the_learning_rate():
    """sqrt(2) b with SGD at lr moves the output as a plain bias would at 2 lr."""
    shift, plain = Shift(3), torch.nn.Parameter(torch.zeros(3))
    x, target = torch.zeros(5, 3), torch.tensor([1.0, -2.0, 0.5])
    for param, lr in ((shift.bias, 0.1), (plain, 0.2)):
        opt = torch.optim.SGD([param], lr=lr)
        out = shift(x) if param is shift.bias else x + plain
        ((out - target) ** 2).mean().backward()
        opt.step()
    assert torch.allclose(shift(x)[0], x[0] + plain, atol=1e-7)


def test_presets_choose_the_layer_style():
    assert parse_spec({"preset": "paper"}).inference.layers == "reference"
    assert parse_spec({}).inference.layers == "bias-before-bn"
    with pytest.raises(ValueError):
        Localizer(8, width=16, blocks=1, layers="custom")
