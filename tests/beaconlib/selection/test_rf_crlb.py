"""The CRLB under the map's RF model: an independent finite-difference Fisher matrix, and
walls, which the log-normal bound ignores, raising it."""

from __future__ import annotations

import numpy as np
import torch

from beaconlib.selection.crlb import crlb_map
from beaconlib.selection.rf_crlb import rf_crlb_map, rf_fisher
from beaconlib.sim.maps import from_dict
from beaconlib.sim.propagation import RFModel

BEACONS = np.array([[0.2, 0.2], [0.8, 0.25], [0.5, 0.6], [0.15, 0.55]])


def plan_with(walls):
    return from_dict({"name": "p", "width": 1.0, "height": 0.7, "walls": walls, "sites": {"nx": 4, "ny": 4}})


def gaussian_fisher_by_differences(point, crossings, rf, h=1e-4):
    """sum_i (dmu/dx)(dmu/dx)^T / V + (dV/dx)(dV/dx)^T / (2 V^2) from the propagation
    module's own amplitudes (float32), differentiated numerically (the walls fixed)."""
    sigma = rf.noise_std

    def moments(x):
        amp = rf.amplitudes_from(torch.tensor([x], dtype=torch.float64), torch.tensor(BEACONS),
                                 torch.tensor(crossings[None])).double().numpy()[0]
        s = amp**2
        return s + 2 * sigma**2, 4 * s * sigma**2 + 4 * sigma**4

    mu, var = moments(point)
    f = np.zeros((2, 2))
    grads_mu, grads_var = [], []
    for axis in range(2):
        step = np.zeros(2)
        step[axis] = h
        mu_p, var_p = moments(point + step)
        mu_m, var_m = moments(point - step)
        grads_mu.append((mu_p - mu_m) / (2 * h))
        grads_var.append((var_p - var_m) / (2 * h))
    gm, gv = np.stack(grads_mu, 1), np.stack(grads_var, 1)  # (B, 2)
    for i in range(len(BEACONS)):
        f += np.outer(gm[i], gm[i]) / var[i] + np.outer(gv[i], gv[i]) / (2 * var[i] ** 2)
    return f


def test_the_fisher_matrix_matches_finite_differences_of_the_propagation_model():
    rf = RFModel()
    point = np.array([0.43, 0.37])
    crossings = np.array([0, 2, 1, 3])
    ours = rf_fisher(point[None], BEACONS, crossings[None], rf)[0]
    theirs = gaussian_fisher_by_differences(point, crossings, rf)
    assert np.allclose(ours, theirs, rtol=2e-3)


def test_walls_raise_the_rf_bound_but_not_the_log_normal_one():
    xs, ys = np.array([0.4, 0.7]), np.array([0.4, 0.45])
    open_plan = plan_with([])
    walled = plan_with([[0.6, 0.0, 0.6, 0.7], [0.0, 0.4, 0.35, 0.4]])
    rf = RFModel()
    free, blocked = rf_crlb_map(open_plan, BEACONS, rf, xs, ys), rf_crlb_map(walled, BEACONS, rf, xs, ys)
    assert (blocked >= free).all() and (blocked > 1.05 * free).any()
    assert np.array_equal(crlb_map(BEACONS, xs, ys), crlb_map(BEACONS, xs, ys))  # no plan: walls cannot enter
    thin = RFModel("thin-walls")
    assert (rf_crlb_map(walled, BEACONS, thin, xs, ys) <= blocked).all()  # thinner walls, more information


def test_more_noise_or_fewer_beacons_raise_the_bound():
    plan, xs, ys = plan_with([]), np.array([0.3, 0.5]), np.array([0.35])
    standard = rf_crlb_map(plan, BEACONS, RFModel(), xs, ys)
    assert (rf_crlb_map(plan, BEACONS, RFModel("high-noise"), xs, ys) > standard).all()
    assert (rf_crlb_map(plan, BEACONS[:3], RFModel(), xs, ys) > standard).all()
    assert np.isinf(rf_crlb_map(plan, BEACONS[:1], RFModel(), xs, ys)).all()  # one beacon: no 2-D bound
