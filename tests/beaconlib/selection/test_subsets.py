from __future__ import annotations

import itertools

import numpy as np
import pytest

from beaconlib.selection.crlb import (
    crlb_closed_form,
    pair_terms,
    rss_constant,
)
from beaconlib.selection.subsets import best_subset, min_crlb_by_size


def test_global_crlb_equals_exhaustive_search():
    rng = np.random.default_rng(2)
    a = rss_constant()
    for n in (7, 12, 18):
        beacons, unknown = rng.uniform(0, 100, (n, 2)), rng.uniform(40, 60, 2)
        v, w = pair_terms(unknown, beacons)
        fast = min_crlb_by_size(v, w, range(3, 6), a)
        for c in range(3, 6):
            brute = min(crlb_closed_form(unknown, beacons[list(s)], a) for s in itertools.combinations(range(n), c))
            assert fast[c] == pytest.approx(brute, rel=1e-9)
            assert best_subset(v, w, c, a)[1] == pytest.approx(brute, rel=1e-9)
