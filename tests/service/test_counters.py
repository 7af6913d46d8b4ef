"""Named counters (service.counters) on both databases: a bump counts one change when its
transaction commits and nothing when it rolls back; a counter that has no row reads 0 and
a bump of it creates nothing."""

from __future__ import annotations

import pytest

from service import counters
from service.db import Database
from service.models import Counter


def value(db: Database, name: str = counters.RESULTS) -> int:
    with db.session() as session:
        return counters.value(session, name)


def test_a_bump_counts_one_change(db):
    before = value(db)
    with db.session() as session:
        counters.bump(session)
        assert counters.value(session) == before + 1  # seen in its own transaction
    assert value(db) == before + 1
    with db.session() as session:
        counters.bump(session, counters.RESULTS)
        counters.bump(session)
    assert value(db) == before + 3


def test_a_bump_in_a_rolled_back_transaction_counts_nothing(db):
    before = value(db)
    with pytest.raises(RuntimeError), db.session() as session:
        counters.bump(session)
        raise RuntimeError("the change failed")
    assert value(db) == before


def test_an_unknown_counter_reads_0_and_a_bump_of_it_creates_nothing(db):
    assert value(db, "no such counter") == 0
    with db.session() as session:
        counters.bump(session, "no such counter")
    assert value(db, "no such counter") == 0
    with db.session() as session:
        assert session.get(Counter, "no such counter") is None


def test_each_counter_counts_apart(db):
    with db.session() as session:
        session.add(Counter(name="other", value=41))
    before = value(db)
    with db.session() as session:
        counters.bump(session, "other")
    assert (value(db, "other"), value(db)) == (42, before)
