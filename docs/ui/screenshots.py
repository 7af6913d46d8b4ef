"""Take the screenshots of docs/ui: a service on a fresh SQLite file with one worker, a smoke
sweep on map 1 (channels 2 and 4 x seeds 0-2, 300 iterations) and a grid layout beside it,
each page in Debian's Chromium 1400 px wide. Writes the PNGs next to this file.

    python docs/ui/screenshots.py [--pages experiments experiment compare new leaderboard maps]"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
from tests.service.helpers import SUBMIT, running_service, stop_processes  # noqa: E402

HERE = Path(__file__).resolve().parent
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking"]
SWEEP = {"name": "channels x seeds", "preset": "smoke", "map": "map1", "placement": {"kind": "learned"},
         "training": {"iterations": 300}}


def submit(url: str, spec: dict, sweep: dict | None = None) -> dict:
    res = httpx.post(url + "/api/v1/experiments", json={"spec": spec, "sweep": sweep}, headers=SUBMIT, timeout=60)
    res.raise_for_status()
    return res.json()


def wait(url: str, experiment_id: int, timeout: float = 900) -> list[dict]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        runs = httpx.get(f"{url}/api/v1/experiments/{experiment_id}", headers=SUBMIT, timeout=60).json()["runs"]
        if all(r["state"] in ("succeeded", "failed", "cancelled") for r in runs):
            return runs
        time.sleep(1)
    raise TimeoutError(f"experiment {experiment_id}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pages", nargs="+", default=["experiments", "experiment", "compare", "new", "leaderboard",
                                                         "maps"])
    opts = parser.parse_args()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp, running_service(f"sqlite:///{tmp}/s.db", Path(tmp) / "art") as (url, _):
        sweep = submit(url, SWEEP, {"channels": [2, 4], "seed": [0, 1, 2]})
        grid = submit(url, {**SWEEP, "name": "grid of 8", "channels": 4,
                            "placement": {"kind": "fixed", "layout": "grid", "count": 8}})
        worker = subprocess.Popen([sys.executable, "-m", "worker", "serve", "--api", url, "--worker-id", "docs",
                                   "--work-dir", f"{tmp}/work", "--group", "1"],
                                  env=dict(os.environ, BEACON_TOKEN="wrk-token", BEACON_THREADS="2"),
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            runs = wait(url, sweep["id"])
            wait(url, grid["id"])
        finally:
            stop_processes(worker, grace=30)
        pages = {"experiments": "/ui/experiments", "experiment": f"/ui/experiments/{sweep['id']}",
                 "compare": "/ui/compare?" + "&".join(f"run={r['id']}" for r in runs[:3]),
                 "new": f"/ui/new?from_run={runs[0]['id']}", "leaderboard": "/ui/leaderboard", "maps": "/ui/maps"}
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = browser.new_context(viewport={"width": 1400, "height": 1000}).new_page()
            page.goto(url + "/ui/sign-in")
            page.fill("#token", "sub-token")
            page.click("#sign-in-submit")
            page.wait_for_selector("#sign-out")
            for name in opts.pages:
                page.goto(url + pages[name])
                if page.query_selector("#charts[data-compare]"):
                    page.wait_for_selector('#charts[data-loaded="1"]', state="attached")
                page.wait_for_load_state("networkidle")
                page.screenshot(path=str(HERE / f"{name}.png"), full_page=True)
                print("wrote", HERE / f"{name}.png")
            browser.close()


if __name__ == "__main__":
    main()
