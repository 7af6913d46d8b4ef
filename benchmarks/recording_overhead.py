"""Rerun logging overhead: seconds spent writing the recording vs training seconds
(target < 2 %), for a learned-placement run with snapshots every N iterations."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import _common  # noqa: F401
from _common import report
from beaconlib.specs import parse_spec
from worker.runner import run_spec


def main():
    iterations = int(sys.argv[1]) if len(sys.argv) > 1 else 3000
    spec = parse_spec({"training": {"iterations": iterations, "log_every": 10, "snapshot_every": 100},
                       "evaluation": {"preset": "smoke"}})
    with tempfile.TemporaryDirectory() as tmp:
        outcome = run_spec(spec, Path(tmp))
        timing = outcome.result["timing"]
        size = (Path(tmp) / "recording.rrd").stat().st_size
    report("recording_overhead", iterations=iterations, train_s=timing["train_seconds"],
           logging_s=timing["logging_seconds"], overhead=timing["logging_seconds"] / timing["train_seconds"],
           target=0.02, rrd_kb=size / 1024)


if __name__ == "__main__":
    main()
