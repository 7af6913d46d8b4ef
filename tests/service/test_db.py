"""Engines and sessions (``service.db``): a session's work commits together or not at all, and
SQLite runs as the service needs it (WAL, foreign keys enforced, writers queued by BEGIN
IMMEDIATE rather than failing), on SQLite and PostgreSQL."""

from __future__ import annotations

import threading

import pytest
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError

from service.db import Database
from service.migrate import upgrade
from service.models import Counter, Job


def _count(db: Database) -> int:
    with db.session() as session:
        return session.scalar(select(func.count()).select_from(Counter))


def test_a_session_commits_at_its_end_and_rolls_back_on_an_error(migrated_url):
    db = Database(migrated_url)
    before = _count(db)
    with db.session() as session:
        session.add(Counter(name="kept", value=1))
    assert _count(db) == before + 1
    with pytest.raises(RuntimeError), db.session() as session:
        session.add(Counter(name="dropped", value=1))
        session.flush()
        raise RuntimeError("the request failed")
    assert _count(db) == before + 1
    db.dispose()


def test_foreign_keys_are_enforced(migrated_url):
    db = Database(migrated_url)
    with pytest.raises(IntegrityError), db.session() as session:
        session.add(Job(run_id=999_999, state="queued", priority=0, attempts=0, max_attempts=1, progress=0.0))
        session.flush()
    db.dispose()


def test_sqlite_is_in_wal_mode_and_writers_queue(tmp_path):
    url = f"sqlite:///{tmp_path / 'b.db'}"
    upgrade(url)
    db = Database(url)
    with db.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
    errors: list[BaseException] = []

    def write(i: int) -> None:
        try:
            for j in range(20):
                with db.session() as session:
                    session.add(Counter(name=f"w{i}-{j}", value=0))
        except BaseException as exc:  # a "database is locked" would land here
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and _count(db) >= 80
    db.dispose()
