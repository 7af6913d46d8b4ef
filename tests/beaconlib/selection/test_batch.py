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


@pytest.mark.parametrize("tdma", ["slot", "cycle"])
def test_batched_local_algorithms_match_the_serial_ones_in_distribution(tdma):
    """Same rules, different random streams: the per-trial CRLB ratios to the optimum at
    c = 3 and c = 6 have the same distribution over 800 deployments, in either TDMA model
    (two-sample Kolmogorov-Smirnov distance below 0.1, the 0.1 % critical value)."""
    trials, n = 800, 12
    unknown, beacons, v, w = deployments(trials, n, seed=4)
    optimum = batch_min_crlbs(v, w, [3, 6], A)
    batched = batch_orders(unknown, beacons, v, w, 100.0, A, np.random.default_rng(6), ALGS, limit=6, tdma=tdma)
    rng = np.random.default_rng(7)
    serial = [selection_orders(unknown[t], beacons[t], 100.0, A, rng, ALGS, limit=6, tdma=tdma) for t in range(trials)]
    for alg in ("local-nearest", "local-crlb"):
        for c in (3, 6):
            fast = prefix_crlbs(v, w, batched[alg], A)[:, c - 1] / optimum[c]
            slow = np.array([crlb_subsets(v[t], w[t], serial[t][alg][:c][None], A)[0] for t in range(trials)])
            slow = slow / optimum[c]
            assert ks_distance(fast, slow) < 0.1, (alg, c)


def ks_distance(x: np.ndarray, y: np.ndarray) -> float:
    """Largest gap between the empirical distribution functions of x and y."""
    grid = np.concatenate([x, y])
    fx = np.searchsorted(np.sort(x), grid, side="right") / len(x)
    fy = np.searchsorted(np.sort(y), grid, side="right") / len(y)
    return float(np.abs(fx - fy).max())


def position_frequencies(orders: np.ndarray, n: int) -> np.ndarray:
    """(n, positions): how often beacon j is the k-th responder, over the rows of ``orders``."""
    return np.stack([(orders == j).mean(0) for j in range(n)])


@pytest.mark.parametrize("alg", ["local-nearest", "local-crlb"])
def test_batched_slot_model_equals_the_slot_by_slot_loop(alg):
    """The batched slot model jumps from response to response (geometric numbers of
    cycles); the serial one walks every slot of every cycle. For one deployment repeated,
    how often each beacon is the k-th responder agrees within sampling error (4 sigma of
    the serial estimate), and the cycle model is told apart from it."""
    unknown, beacons, v, w = deployments(1, 7, seed=12)
    runs, reps, limit = 2500, 20_000, 5
    rng = np.random.default_rng(13)
    serial = np.stack([selection_orders(unknown[0], beacons[0], 100.0, A, rng, [alg], limit)[alg][:limit]
                       for _ in range(runs)])
    tile = (np.repeat(unknown, reps, 0), np.repeat(beacons, reps, 0), np.repeat(v, reps, 0), np.repeat(w, reps, 0))
    expected = position_frequencies(serial, 7)
    tolerance = 4 * np.sqrt(expected * (1 - expected) / runs) + 0.01
    fast = position_frequencies(
        batch_orders(*tile, 100.0, A, np.random.default_rng(14), [alg], limit)[alg][:, :limit], 7
    )
    assert (np.abs(fast - expected) <= tolerance).all(), np.abs(fast - expected).max()
    if alg == "local-crlb":
        cycle = batch_orders(*tile, 100.0, A, np.random.default_rng(14), [alg], limit, tdma="cycle")[alg]
        cycle = position_frequencies(cycle[:, :limit], 7)
        assert (np.abs(cycle - expected) > tolerance).any()


def test_batched_slot_model_blocks_a_bad_second_beacon():
    """As ``test_rules``: A, B on one line through the unknown (both P = 1 by the circle
    rule), C a good third beacon. In the slot model A and B are never the first two
    responders (line 14 keeps the second silent in the cycle of the first); in the cycle
    model they are whenever C does not answer before the second of them."""
    unknown = np.zeros((1, 2))
    beacons = np.array([[[10.0, 0.0], [-10.0, 0.0], [8.0, 30.0]]])
    reps = 4000
    unknown, beacons = np.repeat(unknown, reps, 0), np.repeat(beacons, reps, 0)
    v, w = pair_terms(unknown[:, None], beacons)
    first_two = {}
    for tdma in ("slot", "cycle"):
        order = batch_orders(unknown, beacons, v, w, 100.0, A, np.random.default_rng(3), ["local-crlb"],
                             tdma=tdma)["local-crlb"]
        first_two[tdma] = (np.sort(order[:, :2], 1) == [0, 1]).all(1).mean()
    p_c = 1 - np.hypot(8.0, 30.0) / 100
    assert first_two["slot"] == 0.0
    assert first_two["cycle"] == pytest.approx(1 - p_c * 2 / 3, abs=0.03)


def test_batched_slot_model_first_two_responders_pass_line_14():
    """Over random deployments (all beacons in range), the first two responders of the
    batched slot model never have a bound above r_tx, unless no beacon passes line 14
    with the first one; the cycle model's often do."""
    trials, n = 2000, 10
    unknown, beacons, v, w = deployments(trials, n, seed=21)
    rows = np.arange(trials)
    bad = {}
    for tdma in ("slot", "cycle"):
        order = batch_orders(unknown, beacons, v, w, 100.0, A, np.random.default_rng(22), ["local-crlb"],
                             limit=3, tdma=tdma)["local-crlb"]
        first = order[:, 0]
        pair = prefix_crlbs(v, w, order, A)[:, 1]
        # the bound of the first responder with each other beacon
        with np.errstate(divide="ignore", invalid="ignore"):
            partner = (v[rows, first][:, None] + v) / (A * w[rows, first])
        partner[rows, first] = np.inf
        can_pass = (np.sqrt(partner) <= 100.0).any(1)
        bad[tdma] = ((np.sqrt(pair) > 100.0) & can_pass).sum()
    assert bad["slot"] == 0
    assert bad["cycle"] > 0.05 * trials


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
