from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from beaconlib.experiments import run_experiment
from beaconlib.selection.crlb import (
    crlb_closed_form,
    crlb_fisher,
    crlb_map,
    crlb_subsets,
    pair_terms,
    rss_constant,
)
from beaconlib.selection.study import RF_MAP
from beaconlib.specs import parse_spec


def test_rss_constant():
    assert rss_constant() == pytest.approx((23.0 / (3.92 * math.log(10))) ** 2)


def test_closed_form_equals_fisher_equals_finite_differences():
    rng = np.random.default_rng(0)
    for _ in range(5):
        beacons = rng.uniform(-50, 50, (5, 2))
        unknown = rng.uniform(-10, 10, 2)
        closed, fisher = crlb_closed_form(unknown, beacons), crlb_fisher(unknown, beacons)
        # brute force: numerical Jacobian of the mean RSS (dB) of the log-normal model
        n_p, sigma = 2.3, 3.92

        def mean_rss(p, beacons=beacons, n_p=n_p):
            return -10 * n_p * np.log10(np.linalg.norm(beacons - p, axis=1))

        h = 1e-6
        J = np.stack([(mean_rss(unknown + h * e) - mean_rss(unknown - h * e)) / (2 * h) for e in np.eye(2)], 1)
        brute = np.trace(np.linalg.inv(J.T @ J / sigma**2))
        assert closed == pytest.approx(fisher, rel=1e-9)
        assert brute == pytest.approx(fisher, rel=1e-5)


def test_vectorised_subsets_match_the_closed_form():
    rng = np.random.default_rng(1)
    beacons, unknown = rng.uniform(0, 100, (6, 2)), np.array([50.0, 50.0])
    v, w = pair_terms(unknown, beacons)
    subsets = np.array(list(itertools.combinations(range(6), 3)))
    values = crlb_subsets(v, w, subsets, rss_constant())
    for s, val in zip(subsets, values, strict=True):
        assert val == pytest.approx(crlb_closed_form(unknown, beacons[s]), rel=1e-9)


def test_crlb_map_on_a_floor_plan():
    spec = parse_spec({"kind": "beacon-selection", "placement": {"kind": "fixed", "layout": "grid", "count": 9},
                       "selection": {"study": "floorplan", "grid_step": 0.1, "candidates": 6, "c": 3}})
    result = run_experiment(spec)
    full = np.array(result["error_map"]["values"])
    assert full.shape == (7, 10) and np.isfinite(full).all()
    optimum = np.array(result["crlb_maps"]["global-crlb"]["values"])
    for alg, m in result["crlb_maps"].items():
        if alg == RF_MAP:  # another model's bound (test_rf_crlb.py)
            continue
        # null: an infinite bound (e.g. local-nearest drew three beacons on a line through the point)
        values = np.array([[np.inf if x is None else x for x in row] for row in m["values"]])
        assert (values >= optimum - 1e-12).all(), alg
    assert (full <= optimum + 1e-12).all()  # all beacons bound below any subset of 3
    beacons = np.array([[b["x"], b["y"]] for b in result["placement"]["beacons"]])
    ref = crlb_map(beacons, np.array(result["error_map"]["x"]), np.array(result["error_map"]["y"]))
    assert np.allclose(ref, full)
