from __future__ import annotations

import numpy as np
import pytest

from beaconlib.selection.crlb import (
    crlb_subsets,
    pair_terms,
    rss_constant,
)
from beaconlib.selection.rules import (
    local_crlb_order,
    local_crlb_probability,
    local_nearest_order,
    tdma_responses,
)

A = rss_constant()


def test_local_orders_are_permutations_and_seeded():
    rng = np.random.default_rng(3)
    beacons, unknown = rng.uniform(0, 100, (10, 2)), np.array([50.0, 50.0])
    d = np.linalg.norm(beacons - unknown, axis=1)
    v, w = pair_terms(unknown, beacons)
    for tdma in ("slot", "cycle"):
        a = local_crlb_order(d, beacons, v, w, 100.0, A, np.random.default_rng(7), tdma=tdma)
        b = local_crlb_order(d, beacons, v, w, 100.0, A, np.random.default_rng(7), tdma=tdma)
        assert sorted(a.tolist()) == list(range(10)) and a.tolist() == b.tolist()
        # beacons with d >= r_tx never respond on their own: they come last
        far = np.where(d >= 100.0)[0]
        order = local_nearest_order(d, 100.0, np.random.default_rng(1), tdma=tdma)
        assert set(order[len(order) - len(far):].tolist()) == set(far.tolist())


def test_unknown_tdma_model_is_refused():
    with pytest.raises(ValueError, match="tdma"):
        tdma_responses(3, np.random.default_rng(0), lambda waiting, heard: np.ones(len(waiting)), tdma="frame")


def collinear_pair():
    """A and B on opposite sides of the unknown, on one line with it (their pair bound is
    infinite), both alone within their distance (circle rule: P = 1); C a good third
    beacon (P = 1 - d / r_tx, about 0.69)."""
    unknown = np.zeros(2)
    beacons = np.array([[10.0, 0.0], [-10.0, 0.0], [8.0, 30.0]])
    d = np.linalg.norm(beacons - unknown, axis=1)
    v, w = pair_terms(unknown, beacons)
    return unknown, beacons, d, v, w


def test_line_14_blocks_a_bad_second_beacon_within_the_first_cycle():
    """The slot model's defining behaviour: a beacon deciding in a later slot of the same
    cycle has heard the first response, so line 14 keeps the second of A, B silent. In the
    cycle model both answer in the first cycle (the whole cycle decides on the empty heard
    set), and they are the first two responders about half of the time."""
    _, beacons, d, v, w = collinear_pair()
    probability = local_crlb_probability(d, beacons, v, w, 100.0, A)
    assert probability(np.array([0, 1, 2]), []).tolist() == pytest.approx([1.0, 1.0, 1 - d[2] / 100])
    assert probability(np.array([1]), [0])[0] == 0.0 and probability(np.array([0]), [1])[0] == 0.0
    assert probability(np.array([2]), [0])[0] == pytest.approx(1 - d[2] / 100)
    first_two_bad = {"slot": 0, "cycle": 0}
    runs = 400
    for tdma in first_two_bad:
        rng = np.random.default_rng(11)
        for _ in range(runs):
            order, cycles = tdma_responses(3, rng, probability, tdma=tdma)
            first_two_bad[tdma] += set(order[:2].tolist()) == {0, 1}
            both_in_cycle_0 = {0, 1} <= set(order[cycles == 0].tolist())
            if tdma == "slot":
                # A and B answer in one cycle only with C between them or before them: the
                # second of them then decides on two responses (Eq. 9), not on line 14
                pos = {int(b): k for k, b in enumerate(order)}
                assert not both_in_cycle_0 or pos[2] < max(pos[0], pos[1])
            else:
                assert both_in_cycle_0
    assert first_two_bad["slot"] == 0
    # cycle model: C comes before the second of A, B when it answers in cycle 0 (P = 0.69)
    # and its slot is not the last of the three (2/3)
    assert first_two_bad["cycle"] / runs == pytest.approx(1 - (1 - d[2] / 100) * 2 / 3, abs=0.07)


def test_in_the_slot_model_the_first_two_responders_pass_line_14():
    """Line 14 acts on every second response in the slot model: over random deployments
    the first two responders never have a bound above r_tx (unless no beacon could pass it
    with the first, and the rest were appended); in the cycle model they often do."""
    rng = np.random.default_rng(5)
    bad = {"slot": 0, "cycle": 0}
    for _ in range(300):
        unknown = rng.uniform(100, 200, 2)
        angle, radius = rng.uniform(0, 2 * np.pi, 8), 100 * np.sqrt(rng.uniform(0, 1, 8))
        beacons = unknown + radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], -1)
        d = np.linalg.norm(beacons - unknown, axis=1)
        v, w = pair_terms(unknown, beacons)
        for tdma in bad:
            order, cycles = tdma_responses(8, rng, local_crlb_probability(d, beacons, v, w, 100.0, A), 4, tdma)
            if cycles[1] >= 0:
                bad[tdma] += np.sqrt(crlb_subsets(v, w, order[:2][None], A)[0]) > 100.0
    assert bad["slot"] == 0
    assert bad["cycle"] >= 15
