"""The batched selection algorithms agree with the trial-by-trial ones."""

from __future__ import annotations

import numpy as np
import pytest

from beaconlib.selection import batch, rules
from beaconlib.selection.batch import batch_min_crlbs, batch_orders, prefix_crlbs
from beaconlib.selection.crlb import crlb_subsets, pair_terms, rss_constant
from beaconlib.selection.rules import selection_orders
from beaconlib.selection.subsets import best_subset

A = rss_constant()


ALGS = ("global-nearest", "local-nearest", "local-crlb")


def deployments(trials, n, seed=0):
    rng = np.random.default_rng(seed)
    unknown = rng.uniform(100, 200, (trials, 2))
    angle, radius = rng.uniform(0, 2 * np.pi, (trials, n)), 100 * np.sqrt(rng.uniform(0, 1, (trials, n)))
    beacons = unknown[:, None] + radius[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1)
    v, w = pair_terms(unknown[:, None], beacons)
    return unknown, beacons, v, w


@pytest.mark.parametrize("n,trials", [(6, 30), (11, 30), (18, 3)])
def test_batched_optimum_equals_the_exact_search(n, trials):
    """Against the per-size exhaustive search over combinations; 18 beacons is past the
    2^n table (MAX_MASK_BEACONS) and takes the per-trial path."""
    _, _, v, w = deployments(trials, n)
    sizes = range(3, n + 1) if n <= 11 else range(3, 6)
    batched = batch_min_crlbs(v, w, sizes, A, chunk=7)
    for t in range(trials):
        for c in sizes:
            assert batched[c][t] == pytest.approx(best_subset(v[t], w[t], c, A)[1], rel=1e-9)


def test_prefix_crlbs_equal_the_subset_crlbs():
    _, _, v, w = deployments(20, 9, seed=1)
    orders = np.argsort(np.random.default_rng(2).random((20, 9)), 1)
    prefix = prefix_crlbs(v, w, orders, A)
    for t in range(20):
        for c in range(2, 10):
            assert prefix[t, c - 1] == pytest.approx(crlb_subsets(v[t], w[t], orders[t, :c][None], A)[0], rel=1e-9)


def test_batched_orders_are_seeded_permutations_with_far_beacons_last():
    unknown, beacons, v, w = deployments(50, 10, seed=3)
    beacons[:, 0] = unknown + 150.0  # out of range: never answers on its own
    v, w = pair_terms(unknown[:, None], beacons)
    a = batch_orders(unknown, beacons, v, w, 100.0, A, np.random.default_rng(5), ALGS)
    b = batch_orders(unknown, beacons, v, w, 100.0, A, np.random.default_rng(5), ALGS)
    for alg in ALGS:
        assert np.array_equal(a[alg], b[alg])
        assert (np.sort(a[alg], 1) == np.arange(10)).all()
    assert (a["local-nearest"][:, -1] == 0).all()
    assert (a["global-nearest"][:, -1] == 0).all()


def test_batched_local_algorithms_match_the_serial_ones_in_distribution():
    """Same rules, different random streams: the per-trial CRLB ratios to the optimum at
    c = 6 have the same distribution (compared by quartiles over 800 deployments)."""
    trials, n, c = 800, 12, 6
    unknown, beacons, v, w = deployments(trials, n, seed=4)
    optimum = batch_min_crlbs(v, w, [c], A)[c]
    batched = batch_orders(unknown, beacons, v, w, 100.0, A, np.random.default_rng(6), ALGS, limit=c)
    rng = np.random.default_rng(7)
    serial = [selection_orders(unknown[t], beacons[t], 100.0, A, rng, ALGS, limit=c) for t in range(trials)]
    for alg in ("local-nearest", "local-crlb"):
        fast = prefix_crlbs(v, w, batched[alg], A)[:, c - 1] / optimum
        slow = np.array([crlb_subsets(v[t], w[t], serial[t][alg][:c][None], A)[0] for t in range(trials)]) / optimum
        for q in (25, 50, 75):
            assert np.percentile(fast, q) == pytest.approx(np.percentile(slow, q), rel=0.08), (alg, q)


def test_batched_local_crlb_probabilities_equal_the_serial_rule():
    """For the same heard sets (none, one, several) the batched Table-2 probabilities are
    exactly the serial ones, beacon by beacon."""
    unknown, beacons, v, w = deployments(40, 9, seed=8)
    d = np.linalg.norm(beacons - unknown[:, None], axis=-1)
    batched = batch.local_crlb_probability(d, beacons, v, w, 100.0, A)
    rng = np.random.default_rng(9)
    for size in (0, 1, 2, 5):
        heard = np.zeros((40, 9), dtype=bool)
        for t in range(40):
            heard[t, rng.choice(9, size, replace=False)] = True
        rows = np.arange(40)
        fast = batched(rows, heard, heard.sum(1))
        for t in range(40):
            serial = rules.local_crlb_probability(d[t], beacons[t], v[t], w[t], 100.0, A)
            waiting = np.flatnonzero(~heard[t])
            assert np.allclose(fast[t, waiting], serial(waiting, np.flatnonzero(heard[t]).tolist()), rtol=1e-12)
