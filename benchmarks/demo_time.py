"""``make demo``'s wall time, from start to its last line, as a new user runs it (the demo in
its own process, its output folder new). Target: under 5 minutes (300 s) on the idle 2-core
machine (#23). Prints the wall time, the demo's own closing verdict and ``uptime``'s load
averages before and after (the machine is shared: a loaded machine is slower).

    python benchmarks/demo_time.py        # the demo as `make demo` runs it (DEMO_* knobs apply)"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common  # noqa: F401
from _common import report

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, DEMO_OUT=str(Path(tmp) / "demo-out"), COLUMNS="100")
        started = time.perf_counter()
        proc = subprocess.run([sys.executable, str(ROOT / "examples" / "demo.py")], cwd=ROOT, env=env,
                              capture_output=True, text=True, stdin=subprocess.DEVNULL)
        wall = time.perf_counter() - started
    sys.stdout.write(proc.stdout[-4000:])
    verdict = next((line for line in proc.stdout.splitlines() if line.startswith("the learned placement")), "-")
    after = os.getloadavg()
    report("demo_time", wall_s=wall, target_s=300.0, ratio_to_target=wall / 300.0, exit=proc.returncode,
           load_before=f"{before[0]:.2f}/{before[1]:.2f}/{before[2]:.2f}",
           load_after=f"{after[0]:.2f}/{after[1]:.2f}/{after[2]:.2f}")
    print(f"verdict: {verdict}")
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr[-4000:])
        sys.exit(proc.returncode)


if __name__ == "__main__":
    main()
