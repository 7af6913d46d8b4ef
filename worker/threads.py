"""A fixed CPU thread count and no dynamic threading, for reproducible worker processes.

Importing this module sets ``OMP_NUM_THREADS``/``MKL_NUM_THREADS`` to the worker's thread
count and ``OMP_DYNAMIC``/``MKL_DYNAMIC`` to ``FALSE``: OpenMP and MKL read them once, when
torch loads, so the CLI entry module imports this before anything that imports torch. The
count is ``BEACON_THREADS`` when set, else the CPUs this process may run on; ``--threads``
then fixes torch's pool with ``torch.set_num_threads`` (the CLI does that). Only the
standard library here: torch must not be loaded by this module."""

from __future__ import annotations

import os

THREADS_ENV = "BEACON_THREADS"
DYNAMIC_FLAGS = ("OMP_DYNAMIC", "MKL_DYNAMIC")


def available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def default_threads() -> int:
    """``BEACON_THREADS`` if it is a positive integer, else the CPUs available (an invalid
    value is left for the CLI option to refuse with a message)."""
    value = os.environ.get(THREADS_ENV, "").strip()
    if value.isdigit() and int(value) > 0:
        return int(value)
    return available_cpus()


def pin_environment(threads: int) -> None:
    """The variables OpenMP and MKL read at load time (and child processes inherit)."""
    os.environ["OMP_NUM_THREADS"] = str(threads)
    os.environ["MKL_NUM_THREADS"] = str(threads)
    for flag in DYNAMIC_FLAGS:
        os.environ[flag] = "FALSE"


pin_environment(default_threads())
