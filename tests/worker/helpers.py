"""Shared test helpers of the worker tests."""

from __future__ import annotations

import os
import subprocess
import sys
from contextlib import contextmanager

from service.app import create_app
from service.migrate import upgrade
from service.settings import Settings
from tests.service.helpers import TOKENS
from tests.worker.fake_service import serving


class Exploit:
    """Unpickling this runs a shell command that creates ``marker``."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def run_cli(*args, cwd=None, env=None) -> subprocess.CompletedProcess:
    """``beacon-worker ARGS`` as a child process (output captured, at most 10 minutes)."""
    return subprocess.run([sys.executable, "-m", "worker", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600, env=env)


@contextmanager
def real_service(tmp_path):
    """(base URL, app) of the real service (uvicorn in a thread) on a migrated SQLite file."""
    url = f"sqlite:///{tmp_path / 'beacon.db'}"
    upgrade(url)
    app = create_app(Settings(database_url=url, artifact_dir=tmp_path / "art", tokens=TOKENS), migrate=False)
    with serving(app) as base:
        yield base, app
        app.state.db.dispose()
