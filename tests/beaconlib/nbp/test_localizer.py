from __future__ import annotations

import pytest
import torch

from beaconlib.nbp.localizer import Localizer


def test_paper_localizer_architecture():
    net = Localizer(8, width=1024, blocks=6)
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert len(linears) == 13
    assert linears[0].in_features == 8 and linears[1].in_features == 1024
    assert linears[2].in_features == 256 and linears[-1].out_features == 2
    bns = [m for m in net.modules() if isinstance(m, torch.nn.BatchNorm1d)]
    assert all(not b.affine and b.eps == 1e-4 and b.momentum == pytest.approx(0.01) for b in bns)
    assert net(torch.rand(4, 8)).shape == (4, 2)
