import os
import subprocess
import uuid
from contextlib import contextmanager

import psycopg
import pytest
from sqlalchemy import create_engine, text

from service.migrate import upgrade
from tests.service.helpers import stop_processes

# every worker process a test starts runs one BLAS/OpenMP thread (worker/threads.py reads
# BEACON_THREADS; without it a worker takes every CPU). Four test processes, each with workers
# of two spinning OpenMP threads, on two cores spend most of their CPU waiting on each other: a
# 60-iteration smoke run (imports included) took 17.7 CPU-s in a two-thread worker process at load
# 12 and 5.0 s in a one-thread one.
# The test of the default (tests/worker/test_threads.py) removes it from its child's environment.
os.environ.setdefault("BEACON_THREADS", "1")

# the server to make scratch databases on; each test session (and each benchmark) makes its
# own database with a random name and drops it at the end, so two runs on one machine never
# share or drop each other's schema
SERVER_URL = os.environ.get("BEACON_TEST_POSTGRES_SERVER", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")


def _driver_url(url: str) -> str:
    return url.replace("postgresql+psycopg", "postgresql")


def postgres_available() -> bool:
    try:
        with psycopg.connect(_driver_url(SERVER_URL), connect_timeout=3):
            return True
    except Exception:
        return False


@contextmanager
def scratch_database(prefix: str = "beacon_test", template: str | None = None):
    """A new PostgreSQL database (random name) for the caller alone, empty or a copy of
    ``template`` (a database nobody is connected to); dropped after."""
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    copy = f' TEMPLATE "{template}"' if template else ""
    with psycopg.connect(_driver_url(SERVER_URL), autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"{copy}')
    try:
        yield SERVER_URL.rsplit("/", 1)[0] + "/" + name
    finally:
        with psycopg.connect(_driver_url(SERVER_URL), autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _require_postgres() -> None:
    if not postgres_available():
        if os.environ.get("CI") == "true":
            pytest.fail("PostgreSQL must be reachable when CI=true (" + SERVER_URL + ")")
        pytest.skip("PostgreSQL at 127.0.0.1:5432 is unreachable; skipping PostgreSQL tests")


@pytest.fixture(scope="session")
def pg_url():
    """A database of this session's own (empty at first; ``reset_postgres`` empties it)."""
    _require_postgres()
    with scratch_database() as url:
        yield url


@pytest.fixture(scope="session")
def pg_template():
    """A database migrated to head once per session: each test that wants a migrated
    PostgreSQL gets a copy (``CREATE DATABASE ... TEMPLATE``: a file copy on the server,
    not the migrations run again)."""
    _require_postgres()
    with scratch_database("beacon_template") as url:
        upgrade(url)
        yield url


@pytest.fixture
def pg_migrated_url(pg_template):
    """A fresh PostgreSQL database at head for one test (dropped after)."""
    with scratch_database(template=pg_template.rsplit("/", 1)[1]) as url:
        yield url


def reset_postgres(url: str) -> None:
    """Empty a database this process made (``scratch_database``): never another's."""
    assert "beacon_" in url.rsplit("/", 1)[-1], "reset_postgres only empties scratch databases"
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text("DROP SCHEMA public CASCADE"))
        conn.execute(text("CREATE SCHEMA public"))
    engine.dispose()


def pytest_collection_modifyitems(config, items):
    """Tests that run on PostgreSQL (a ``postgres`` parameter, or a PostgreSQL fixture) carry
    the ``postgres`` marker, so ``-m "not postgres"`` leaves them out."""
    pg_fixtures = {"pg_url", "pg_template", "pg_migrated_url"}
    for item in items:
        params = getattr(getattr(item, "callspec", None), "params", {})
        on_postgres = any(isinstance(v, str) and v == "postgres" for v in params.values())
        if on_postgres or pg_fixtures & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.postgres)
    _long_modules_first(items)


def _long_modules_first(items) -> None:
    """Modules with ``slow`` tests (real processes, the built-in maps, waits on schedulers)
    run first, each module's tests kept together and in their order: with ``-n`` the long
    ones start at once instead of leaving one worker busy at the end while the other idles.
    A stable sort, so the order is the same in every process (pytest-xdist checks that)."""
    def module(item):
        return item.nodeid.split("::", 1)[0]

    slow = {module(item) for item in items if item.get_closest_marker("slow")}
    first = {m: i for i, m in enumerate(dict.fromkeys(module(item) for item in items))}
    items.sort(key=lambda item: (module(item) not in slow, first[module(item)]))


# -- a test that starts a process is slow --------------------------------------------------
# ``make check`` (-m "not slow") is the loop without real processes. A test that starts one
# (the service, a worker, the CLI, a probe interpreter, a scheduler, a browser) without the
# ``slow`` marker fails at once, saying so, so the loop stays fast as tests are added.
_process_allowed = True
_popen_init = subprocess.Popen.__init__


def _guarded_popen_init(self, args, *rest, **kwargs):
    if not _process_allowed:
        shown = args if isinstance(args, str) else " ".join(map(str, list(args)[:3]))
        raise AssertionError(f"this test starts a process ({shown}): mark it slow "
                             "(tests/conftest.py, docs/testing.md)")
    _popen_init(self, args, *rest, **kwargs)
    if _started is not None:
        _started.append(self)


subprocess.Popen.__init__ = _guarded_popen_init

# -- no process outlives the test that started it --------------------------------------------
# A process test that fails half-way (a wait that timed out) used to leave its workers running:
# they went on training and polling for the rest of the suite, on the same two cores, and the
# load they added failed the next process tests in turn. What a test's body started is stopped
# when the body ends. Processes a fixture starts in its setup belong to the fixture, and so
# does one a test body starts for a fixture that outlives the test (a module's shared worker):
# its starter sets ``proc.outlives_its_test = True`` and the fixture's teardown stops it.
_started: list[subprocess.Popen] | None = None


def _reap(processes: list[subprocess.Popen]) -> None:
    stop_processes(*(p for p in processes if not getattr(p, "outlives_its_test", False)))  # never raises


@contextmanager
def _processes_if_slow(item):
    global _process_allowed
    _process_allowed = item.get_closest_marker("slow") is not None
    try:
        yield
    finally:
        _process_allowed = True


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item):
    with _processes_if_slow(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    global _started
    _started = []
    try:
        with _processes_if_slow(item):
            return (yield)
    finally:
        started, _started = _started, None
        _reap(started)
