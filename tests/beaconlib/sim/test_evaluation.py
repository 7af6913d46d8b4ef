from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from beaconlib.sim.evaluation import EvalConfig, evaluate
from beaconlib.sim.layouts import make_placement
from beaconlib.sim.maps import load_map
from beaconlib.sim.propagation import RFModel


def test_evaluation_of_a_constant_predictor_is_the_rms_distance():
    plan = load_map("map1")
    placement = make_placement(plan, layout="grid", channels=2, count=4)
    config = EvalConfig(step=0.05, offset=0.025, draws=3, block=1)
    centre = torch.tensor([0.5, 0.35])
    result = evaluate(plan, RFModel(), placement.positions, placement.assignment(),
                      lambda p: centre.expand(len(p), 2), config, torch.Generator().manual_seed(0))
    xs, ys = np.meshgrid(result.xs, result.ys)
    d2 = (xs - 0.5) ** 2 + (ys - 0.35) ** 2
    assert result.metrics["rmse"] == pytest.approx(math.sqrt(d2.mean()), rel=1e-6)
    assert result.metrics["max_error"] == pytest.approx(math.sqrt(d2.mean()), rel=1e-6)
    assert np.allclose(result.error_map, np.sqrt(d2))
    assert result.metrics["median_error"] == pytest.approx(
        np.quantile(np.sqrt(d2), 0.5, method="inverted_cdf"), abs=2e-4
    )
    assert result.metrics["p90_error"] == pytest.approx(np.quantile(np.sqrt(d2), 0.9, method="inverted_cdf"), abs=2e-4)
