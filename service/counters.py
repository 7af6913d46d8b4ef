"""Named counters, bumped in the transaction that changes what they count, so a cache keyed
on one is never stale: ``results`` moves when a job succeeds or a run is deleted (what the
leaderboard and the experiment recordings show). One row each (migration 0008); the bump is
an ``UPDATE ... SET value = value + 1``, so two transactions that bump it queue at its row."""

from __future__ import annotations

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from service.models import Counter

RESULTS = "results"


def bump(session: Session, name: str = RESULTS) -> None:
    """Count one change (call it last in the transaction: its row lock is held to the end)."""
    session.execute(update(Counter).where(Counter.name == name).values(value=Counter.value + 1))


def value(session: Session, name: str = RESULTS) -> int:
    return session.scalar(select(Counter.value).where(Counter.name == name)) or 0
