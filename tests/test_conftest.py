"""The suite's own guards (tests/conftest.py), run on an inner pytest session with that
conftest: a test that starts a process without the ``slow`` marker fails saying so, and a
process a test's body started does not outlive the test, even when the test fails half-way,
unless it is marked as a fixture's (``outlives_its_test``)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # an inner pytest process
ROOT = Path(__file__).resolve().parents[1]
INNER = '''
import subprocess
import pytest

@pytest.mark.slow
def test_fails_with_a_worker_still_running():
    proc = subprocess.Popen(["sleep", "600"])
    open({pidfile!r}, "w").write(str(proc.pid))
    assert False, "a wait that timed out"

@pytest.mark.slow
def test_starts_one_a_fixture_stops():
    proc = subprocess.Popen(["sleep", "600"])
    proc.outlives_its_test = True  # what a module fixture's shared worker sets
    open({keptfile!r}, "w").write(str(proc.pid))

def test_starts_a_process_unmarked():
    subprocess.run(["true"])
'''


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_guards_fail_an_unmarked_process_and_reap_what_a_failed_test_left(tmp_path):
    shutil.copy(ROOT / "tests" / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_inner.py").write_text(INNER.format(pidfile=str(tmp_path / "pid"),
                                                         keptfile=str(tmp_path / "kept")))
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
                          "test_inner.py"], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert "2 failed" in res.stdout, res.stdout[-3000:]
    assert "mark it slow" in res.stdout  # the unmarked one, refused at its first process
    pid, kept = int((tmp_path / "pid").read_text()), int((tmp_path / "kept").read_text())
    try:
        assert not alive(pid)  # stopped when its test ended, not left to the rest of the suite
        assert alive(kept)  # left to the fixture that owns it
    finally:
        for p in (pid, kept):
            if alive(p):
                os.kill(p, 9)
