"""Shared test helpers of the worker tests."""

from __future__ import annotations

import os
import subprocess
import sys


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
