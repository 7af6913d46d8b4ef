"""`make demo`: start the service on SQLite, start one worker, submit the main comparison
(learned placement on map1 vs the best hand-crafted layout with learned inference and with
kNN), follow progress, print the table and the recordings, stop what it started.

Training is shortened to DEMO_ITERATIONS (default 6000) so the demo ends in minutes on two
cores; `make reproduce` runs the full quick preset."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
from rich.console import Console
from rich.live import Live
from rich.table import Table

from beaconlib import PRESETS, JobState

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "demo-out"
ITERATIONS = int(os.environ.get("DEMO_ITERATIONS", "6000"))
SPECS = ["learned_map1.json", "human_learned_map1.json", "human_knn_map1.json"]
console = Console()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def table(runs: list[dict], names: dict[int, str]) -> Table:
    t = Table(title="Beacon Lab demo: map1, 8 channels, standard propagation")
    for col in ("run", "method", "state", "progress", "beacons", "RMSE", "Max Error"):
        t.add_column(col)
    for r in runs:
        t.add_row(names.get(r["id"], str(r["id"])), r["method"], r["state"], f"{100 * r['progress']:.0f}%",
                  "-" if r["num_beacons"] is None else str(r["num_beacons"]),
                  "-" if r["rmse"] is None else f"{r['rmse']:.4f}",
                  "-" if r["max_error"] is None else f"{r['max_error']:.4f}")
    return t


def main() -> int:
    OUT.mkdir(exist_ok=True)
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    env = dict(os.environ, BEACON_DATABASE_URL=f"sqlite:///{OUT / 'beacon-lab.db'}",
               BEACON_ARTIFACT_DIR=str(OUT / "artifacts"), BEACON_PORT=str(port),
               BEACON_TOKENS=json.dumps({"demo-submit": ["submit"], "demo-worker": ["worker"]}))
    started = time.time()
    console.print(f"[bold]starting the service[/] on {url} (SQLite at {OUT / 'beacon-lab.db'})")
    service = subprocess.Popen([sys.executable, "-m", "service", "serve"], env=env)
    worker = None
    try:
        deadline = time.time() + 120
        while True:
            try:
                if httpx.get(url + "/healthz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.time() > deadline or service.poll() is not None:
                console.print("[red]the service did not start[/]")
                return 1
            time.sleep(0.3)
        console.print("[bold]starting one worker[/]")
        worker = subprocess.Popen([sys.executable, "-m", "worker", "serve", "--api", url, "--token", "demo-worker",
                                   "--work-dir", str(OUT / "work")], env=env)
        client = httpx.Client(base_url=url, headers={"Authorization": "Bearer demo-submit"}, timeout=60)
        names = {}
        for name in SPECS:
            spec = json.loads((ROOT / "examples" / name).read_text())
            if spec.get("inference", {}).get("kind", "learned") == "learned":
                spec.setdefault("training", {})["iterations"] = ITERATIONS
            res = client.post("/api/v1/experiments", json={"spec": spec})
            res.raise_for_status()
            run = res.json()["runs"][0]
            names[run["id"]] = spec["name"]
        ids = list(names)
        with Live(console=console, refresh_per_second=1) as live:
            while True:
                runs = [client.get(f"/api/v1/runs/{i}").json() for i in ids]
                live.update(table(runs, names))
                if all(JobState(r["state"]).final for r in runs):
                    break
                time.sleep(2)
        console.print()
        for r in runs:
            if r["state"] != JobState.SUCCEEDED:
                console.print(f"[red]run {r['id']} {r['state']}: {r['error']}[/]")
                continue
            dest = OUT / f"run-{r['id']}-{r['method'].replace('/', '_').replace(':', '-')}.rrd"
            dest.write_bytes(client.get(f"/api/v1/runs/{r['id']}/artifacts/recording.rrd").content)
            png = client.get(f"/api/v1/runs/{r['id']}/error-map?format=png")
            dest.with_suffix(".png").write_bytes(png.content)
            console.print(f"{names[r['id']]}: [cyan]rerun {dest.relative_to(ROOT)}[/]  (error map: "
                          f"{dest.with_suffix('.png').relative_to(ROOT)})")
        console.print(f"\nleaderboard: {url}/api/v1/leaderboard (while running); demo wall time "
                      f"{time.time() - started:.0f} s")
        full = PRESETS["quick"]["training"]["iterations"]
        if ITERATIONS < full:
            # say so, or a first-time user reads the short run as the method's result
            console.print(f"[dim]{ITERATIONS} iterations is a shortened run: the learned placement is still "
                          f"selecting (hundreds of beacons); at the quick preset's {full:,} it keeps ~50 and "
                          "beats nbp:beacon9 (make reproduce; docs/reproduction.md).[/]")
        return 0 if all(r["state"] == JobState.SUCCEEDED for r in runs) else 1
    finally:
        for proc in (worker, service):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    proc.kill()


if __name__ == "__main__":
    sys.exit(main())
