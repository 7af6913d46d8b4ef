"""server-side sign-in sessions; a change counter the caches key on; ids never given twice.

- ``web_sessions``: the pages' sessions (the cookie holds a random id; the table its SHA-256,
  the token's digest, the session's CSRF token, when it began, was last seen and expires).
- ``counters``: named counters bumped in the transaction that changes what they count
  (``results``: a job succeeded, a run or experiment was deleted); the leaderboard and the
  experiment recordings are cached by it.
- SQLite gives a deleted row's id to the next row unless the table says ``AUTOINCREMENT``:
  maps, experiments, runs, jobs, artifacts and datasets are rebuilt with it (PostgreSQL's
  sequences never give an id twice: nothing changes there). The rebuild copies each table
  as it stands, its CREATE statement rewritten only where the key is declared, and makes
  its indexes again; foreign keys are off while it runs (``migrations/env.py``) and checked
  once it is done.

Revision ID: 0008
Revises: 0007
"""

import re

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None

REBUILT = ("maps", "experiments", "runs", "jobs", "artifacts", "datasets")
KEY_COLUMN = re.compile(r"^(\s*)id INTEGER NOT NULL,", re.MULTILINE)
KEY_CLAUSE = re.compile(r"^\s*PRIMARY KEY \(id\),?\s*\n", re.MULTILINE)


def upgrade() -> None:
    op.create_table(
        "web_sessions",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("id_sha256", sa.String(64), nullable=False, unique=True),
        sa.Column("token_sha256", sa.String(64), nullable=False),
        sa.Column("csrf", sa.String(64), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("last_seen_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("expires_at", sa.DateTime(timezone=True), nullable=False),
    )
    op.create_index("ix_web_sessions_token", "web_sessions", ["token_sha256"])
    op.create_index("ix_web_sessions_expires", "web_sessions", ["expires_at"])
    counters = op.create_table(
        "counters",
        sa.Column("name", sa.String(40), primary_key=True),
        sa.Column("value", sa.BigInteger, nullable=False),
    )
    op.bulk_insert(counters, [{"name": "results", "value": 0}])
    bind = op.get_bind()
    if bind.dialect.name == "sqlite":
        _rebuild_with_autoincrement(bind, REBUILT, autoincrement=True)


def downgrade() -> None:
    bind = op.get_bind()
    if bind.dialect.name == "sqlite":
        _rebuild_with_autoincrement(bind, REBUILT, autoincrement=False)
    op.drop_table("counters")
    op.drop_index("ix_web_sessions_expires", table_name="web_sessions")
    op.drop_index("ix_web_sessions_token", table_name="web_sessions")
    op.drop_table("web_sessions")


def _rebuild_with_autoincrement(bind, tables, autoincrement: bool) -> None:
    if bind.exec_driver_sql("PRAGMA foreign_keys").scalar():
        # dropping a table with foreign keys on deletes the rows that refer to it
        raise RuntimeError("migration 0008 rebuilds tables on SQLite and needs foreign keys off "
                           "(migrations/env.py turns them off before the migrations' transaction)")
    for table in tables:
        create = bind.exec_driver_sql("SELECT sql FROM sqlite_master WHERE type = 'table' AND name = ?",
                                      (table,)).scalar()
        indexes = [sql for (sql,) in bind.exec_driver_sql(
            "SELECT sql FROM sqlite_master WHERE type = 'index' AND tbl_name = ? AND sql IS NOT NULL", (table,))]
        body = create[create.index("("):]
        if autoincrement:
            if "AUTOINCREMENT" in body:
                continue
            body, found = KEY_COLUMN.subn(r"\1id INTEGER NOT NULL PRIMARY KEY AUTOINCREMENT,", body, count=1)
            body, dropped = KEY_CLAUSE.subn("", body, count=1)
        else:
            if "AUTOINCREMENT" not in body:
                continue
            body, found = re.subn(r"id INTEGER NOT NULL PRIMARY KEY AUTOINCREMENT,", "id INTEGER NOT NULL,", body,
                                  count=1)
            body, dropped = re.subn(r"(\n\s*)(CONSTRAINT|FOREIGN KEY|UNIQUE|\))", r"\1PRIMARY KEY (id), \n\t\2", body,
                                    count=1)
        if not (found and dropped):
            raise RuntimeError(f"migration 0008: the key of table {table} is not declared as expected: {create}")
        columns = ", ".join(f'"{row[1]}"' for row in bind.exec_driver_sql(f'PRAGMA table_info("{table}")'))
        bind.exec_driver_sql(f'CREATE TABLE "_rebuilt_{table}" {body}')
        bind.exec_driver_sql(f'INSERT INTO "_rebuilt_{table}" ({columns}) SELECT {columns} FROM "{table}"')
        bind.exec_driver_sql(f'DROP TABLE "{table}"')
        bind.exec_driver_sql(f'ALTER TABLE "_rebuilt_{table}" RENAME TO "{table}"')
        for sql in indexes:
            bind.exec_driver_sql(sql)
    broken = bind.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
    if broken:
        raise RuntimeError(f"migration 0008: rows whose foreign key points nowhere after the rebuild: {broken[:5]}")
