"""Runs that share the machine (#38): one ``beacon-worker run`` alone against two and four
started at once, under each way of choosing threads, in one run of this script.

Each configuration starts N real ``beacon-worker run`` processes at the same moment on the
same spec (the quick preset's learned placement on map 1, 8 channels), waits for all of
them, and reads each run's training rate (``timing.iterations_per_second`` of its
``result.json``) and the wall time of the whole batch. Two figures per configuration:

- **training throughput**: the runs' iterations per second summed, over one default run
  alone (the issue's measure);
- **batch throughput**: N x (one default run's wall time alone) / (the batch's wall time),
  start-up, compilation and evaluation included.

The settings (``--settings``):

- ``old``: what main 3780344 did: every CPU, whatever the caller said, OpenMP's own
  wait policy (threads spin about 3 ms before they sleep);
- ``default``: nothing set by the caller (worker/threads.py: every CPU, passive waiting);
- ``caller-omp1``: the caller sets ``OMP_NUM_THREADS=1`` (honoured since #38);
- ``beacon1``: ``BEACON_THREADS=1``;
- ``active``: every CPU with ``OMP_WAIT_POLICY=ACTIVE`` (threads spin for minutes: the worst case).

    python benchmarks/concurrency.py                       # every setting at 1, 2 and 4 at once
    python benchmarks/concurrency.py --counts 1 2 --settings old default --iterations 400"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common  # noqa: F401
from _common import report

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "learned_map1.json"
CALLER = ("BEACON_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OMP_WAIT_POLICY", "OMP_DYNAMIC", "MKL_DYNAMIC")
# the old behaviour exactly: worker/threads.py's pinning without the wait policy it now sets
OLD = ("import os, runpy, worker.threads; os.environ.pop('OMP_WAIT_POLICY', None); "
       "runpy.run_module('worker', run_name='__main__')")


def setting_env(name: str, cpus: int) -> tuple[dict, list[str]]:
    """The environment and interpreter arguments of one process under setting ``name``."""
    env = {k: v for k, v in os.environ.items() if k not in CALLER}
    if name == "old":
        return {**env, "BEACON_THREADS": str(cpus)}, ["-c", OLD]
    extra = {"default": {}, "caller-omp1": {"OMP_NUM_THREADS": "1"}, "beacon1": {"BEACON_THREADS": "1"},
             "active": {"OMP_WAIT_POLICY": "ACTIVE"}}[name]
    return {**env, **extra}, ["-m", "worker"]


def batch(name: str, count: int, iterations: int, folder: Path, cpus: int) -> dict:
    env, head = setting_env(name, cpus)
    outs = [folder / f"{name}-{count}-{i}" for i in range(count)]
    args = ["run", str(SPEC), "--preset", "quick", "--set", f"training.iterations={iterations}", "-q"]
    started = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, *head, *args, "--out", str(out)], cwd=ROOT, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
             for out in outs]
    errors = [p.communicate()[1] for p in procs]
    wall = time.perf_counter() - started
    rates, threads = [], set()
    for proc, out, stderr in zip(procs, outs, errors, strict=True):
        if proc.returncode != 0:
            raise SystemExit(f"{name} x{count}: a run failed ({proc.returncode}): {stderr.decode()[-2000:]}")
        doc = json.loads((out / "result.json").read_text())
        rates.append(doc["timing"]["iterations_per_second"])
        threads.add(doc["environment"]["threads"])
    return {"setting": name, "count": count, "rates": rates, "total": sum(rates), "wall": wall,
            "threads": sorted(threads)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--settings", nargs="+", default=["old", "default", "caller-omp1", "beacon1", "active"])
    parser.add_argument("--iterations", type=int, default=1000)
    opts = parser.parse_args()
    from worker.threads import available_cpus

    cpus = available_cpus()
    load_before = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        # the reference first: one default run alone (its wall time and training rate)
        reference = batch("default", 1, opts.iterations, Path(tmp), cpus)
        for count in opts.counts:
            for name in opts.settings:
                rows.append(reference if (name, count) == ("default", 1) else
                            batch(name, count, opts.iterations, Path(tmp), cpus))
                row = rows[-1]
                row["training_ratio"] = row["total"] / reference["total"]
                row["batch_ratio"] = count * reference["wall"] / row["wall"]
                print(f"{name:>12} x{count}: threads {row['threads']}, it/s per run "
                      f"{', '.join(f'{r:.1f}' for r in row['rates'])}, total {row['total']:.1f} "
                      f"({row['training_ratio']:.2f}x), batch {row['wall']:.1f} s ({row['batch_ratio']:.2f}x)",
                      flush=True)
    load_after = os.getloadavg()
    print("\n| setting | at once | threads each | it/s per run | total it/s | vs one default alone "
          "| batch wall s | batch throughput |")
    print("|---|---|---|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['setting']} | {row['count']} | {', '.join(map(str, row['threads']))} | "
              f"{' / '.join(f'{r:.1f}' for r in row['rates'])} | {row['total']:.1f} | {row['training_ratio']:.2f}x | "
              f"{row['wall']:.1f} | {row['batch_ratio']:.2f}x |")
    two = next((r for r in rows if (r["setting"], r["count"]) == ("default", 2)), None)
    report("concurrency", cpus=cpus, iterations=opts.iterations, reference_its=reference["total"],
           two_default_ratio=two["training_ratio"] if two else float("nan"), target=1.0,
           load_before=f"{load_before[0]:.2f}/{load_before[1]:.2f}/{load_before[2]:.2f}",
           load_after=f"{load_after[0]:.2f}/{load_after[1]:.2f}/{load_after[2]:.2f}")


if __name__ == "__main__":
    main()
