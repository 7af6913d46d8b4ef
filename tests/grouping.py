"""Whether grouped training can batch on this CPU, for the tests of grouping.

``GroupTrainer`` refuses a group whose batched localizer would not give each member's numbers
bit for bit (``NotExact``), and the members then train alone: still their runs' own numbers.
On some CPUs (seen on an AVX2-only one) ``baddbmm`` rounds differently from one member's own
``addmm`` for every shape, so nothing groups there. Tests that check a member's numbers check
them either way; tests of what only a batch does (group sizes, members leaving a batch) skip
there with this reason."""

from __future__ import annotations

from functools import cache

import pytest
import torch

from beaconlib.nbp.group import GroupTrainer, NotExact
from beaconlib.nbp.run import build_trainer
from beaconlib.specs import parse_spec
from tests.beaconlib.conftest import small_plan

REASON = ("this CPU's batched GEMMs round differently from a member's own, so GroupTrainer trains members "
          "alone (NotExact; tests/beaconlib/nbp/test_group.py checks that fallback)")


@cache
def exact() -> bool:
    """Two smoke members of the tests' shapes batch bit for bit on this CPU."""
    specs = [parse_spec({"preset": "smoke", "seed": s, "placement": {"kind": "learned"}}) for s in (0, 1)]
    try:
        GroupTrainer([build_trainer(s, small_plan(), torch.device("cpu")) for s in specs])
    except NotExact:
        return False
    return True


def require_exact_batching() -> None:
    if not exact():
        pytest.skip(REASON)
