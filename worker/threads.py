"""How many CPU threads a worker process computes with, chosen once before torch loads.

Importing this module fixes the environment OpenMP and MKL read once, when torch loads (so
the CLI entry module imports it before anything that imports torch):

- the thread count, first of: ``BEACON_THREADS``; the caller's ``OMP_NUM_THREADS``, then
  ``MKL_NUM_THREADS`` (the convention numpy, torch, scikit-learn and threadpoolctl honour: a
  caller that set one is obeyed); else every CPU this process may run on, which is what a
  run alone is fastest with. ``--threads`` then wins over all of these (the CLI calls
  :func:`pin_environment` and ``torch.set_num_threads`` with it).
- ``OMP_DYNAMIC`` / ``MKL_DYNAMIC`` ``FALSE``: the count does not follow the load, so two
  processes sum in the same order (results repeat).
- ``OMP_WAIT_POLICY`` ``PASSIVE`` unless the caller chose a policy: an OpenMP thread that
  waits for work sleeps instead of spinning. Alone it costs nothing measurable; when several
  runs share the CPUs, spinning threads steal the cores the working ones need, and two
  default runs at once on two cores trained at 0.20-0.35x the speed of one alone
  (benchmarks/concurrency.py, docs/benchmarks.md).

Only the standard library here: torch must not be loaded by this module."""

from __future__ import annotations

import os

THREADS_ENV = "BEACON_THREADS"
CALLER_ENVS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")  # what a caller may have set, in order
DYNAMIC_FLAGS = ("OMP_DYNAMIC", "MKL_DYNAMIC")
WAIT_POLICY_ENV, WAIT_POLICY = "OMP_WAIT_POLICY", "PASSIVE"


def available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _count(value: str | None) -> int | None:
    """A positive thread count from an environment value, else None. OpenMP allows a list
    (``4,2``: outer and nested levels); its first entry is the one the pool uses."""
    first = (value or "").split(",")[0].strip()
    return int(first) if first.isdigit() and int(first) > 0 else None


def thread_source() -> tuple[int, str]:
    """The thread count this process takes when ``--threads`` is not given, and where it
    came from (``BEACON_THREADS``, ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS`` or ``cpus``).
    An invalid ``BEACON_THREADS`` is skipped here and left for the CLI option to refuse."""
    for name in (THREADS_ENV, *CALLER_ENVS):
        count = _count(os.environ.get(name))
        if count is not None:
            return count, name
    return available_cpus(), "cpus"


def default_threads() -> int:
    """``BEACON_THREADS``, else the caller's ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS``, else
    the CPUs available."""
    return thread_source()[0]


def pin_environment(threads: int) -> None:
    """The variables OpenMP and MKL read at load time (and child processes inherit)."""
    os.environ["OMP_NUM_THREADS"] = str(threads)
    os.environ["MKL_NUM_THREADS"] = str(threads)
    for flag in DYNAMIC_FLAGS:
        os.environ[flag] = "FALSE"
    os.environ.setdefault(WAIT_POLICY_ENV, WAIT_POLICY)


def busy_note(threads: int, source: str) -> str | None:
    """One line for a run that takes every CPU (nobody chose its count) on a machine whose
    one-minute load already fills them, with the fix; None otherwise."""
    if source != "cpus" or threads < 2:
        return None
    try:
        load = os.getloadavg()[0]
    except OSError:
        return None
    cpus = available_cpus()
    if load < cpus:
        return None
    return (f"note: load {load:.1f} on {cpus} CPUs: this run shares them with other work; "
            f"when several runs share a machine, give each {THREADS_ENV}=1 (or --threads 1)")


# what this process was told (or not) before it pinned anything: pinning sets OMP_NUM_THREADS
CHOSEN = thread_source()
pin_environment(CHOSEN[0])
