"""How long the client commands take to answer, as a user types them (each a new process):
``beacon-worker --help``, ``runs list`` against a running service, ``submit`` of a spec with
a typo. Target: under 1 s each on the idle 2-core machine (#23). The reference is the same
process importing torch, which these commands used to load (the figure they no longer pay).

    python benchmarks/cli_latency.py [--repeats 5]

Prints the median and best wall time of each command over the repeats, the torch reference
and ``uptime``'s load averages (the machine is shared: a loaded machine is slower)."""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common  # noqa: F401
from _common import report

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "latency-submit"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def timed(args: list[str], env: dict, repeats: int) -> tuple[float, float, int]:
    """(median, best) seconds of ``args`` as a new process, and its exit code."""
    times, code = [], None
    for _ in range(repeats):
        started = time.perf_counter()
        code = subprocess.run(args, cwd=ROOT, env=env, capture_output=True).returncode
        times.append(time.perf_counter() - started)
    return statistics.median(times), min(times), code


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    repeats = parser.parse_args().repeats
    with tempfile.TemporaryDirectory() as tmp:
        port = free_port()
        api = f"http://127.0.0.1:{port}"
        env = dict(os.environ, BEACON_DATABASE_URL=f"sqlite:///{tmp}/db.sqlite", BEACON_ARTIFACT_DIR=f"{tmp}/art",
                   BEACON_PORT=str(port), BEACON_HOST="127.0.0.1",
                   BEACON_TOKENS=json.dumps({TOKEN: ["submit"]}))
        service = subprocess.Popen([sys.executable, "-m", "service", "serve"], env=env, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
        try:
            import httpx

            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                try:
                    if httpx.get(api + "/healthz", timeout=2).status_code == 200:
                        break
                except httpx.HTTPError:
                    time.sleep(0.2)
            bad = Path(tmp) / "typo.json"
            bad.write_text(json.dumps({"map": "map1", "training": {"iteratons": 10}}))
            client_env = {k: v for k, v in os.environ.items() if not k.startswith("BEACON_")}
            client_env.update(BEACON_API=api, BEACON_TOKEN=TOKEN, BEACON_HOME=tmp)
            worker = [sys.executable, "-m", "worker"]
            figures = {}
            for name, args in (("help", ["--help"]), ("runs_list", ["runs", "list"]),
                               ("submit_bad_spec", ["submit", str(bad)])):
                median, best, code = timed([*worker, *args], client_env, repeats)
                figures[f"{name}_s"], figures[f"{name}_best_s"] = median, best
                figures[f"{name}_exit"] = code
            torch_s, _, _ = timed([sys.executable, "-c", "import torch"], client_env, repeats)
        finally:
            service.terminate()
            service.wait(30)
    load = os.getloadavg()
    slowest = max(figures["help_s"], figures["runs_list_s"], figures["submit_bad_spec_s"])
    report("cli_latency", **figures, import_torch_s=torch_s, slowest_vs_torch=slowest / torch_s, target_s=1.0,
           repeats=repeats, load=f"{load[0]:.2f}/{load[1]:.2f}/{load[2]:.2f}")


if __name__ == "__main__":
    main()
