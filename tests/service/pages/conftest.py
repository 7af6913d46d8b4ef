"""A real service (uvicorn subprocess, SQLite) and, when a test starts one, a real worker
process; Debian's Chromium driven by Playwright for the browser tests."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import httpx
import pytest

from tests.service.helpers import SUBMIT, running_service, stop_processes

CHROMIUM = "/usr/bin/chromium"
# Debian's Chromium as the lead's brief gives it; SwiftShader draws WebGL without a GPU
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--enable-unsafe-swiftshader",
                 "--use-angle=swiftshader"]
SWEEP_SPEC = {"name": "ui sweep", "preset": "smoke", "map": "map1", "channels": 4,
              "placement": {"kind": "learned"}, "inference": {"kind": "learned"}}


def require_browser():
    """Chromium and Playwright, which CI installs (.ci/run): missing there is a failure."""
    missing = [what for what, ok in (("chromium", os.path.exists(CHROMIUM)),
                                     ("playwright", shutil.which("playwright") or _has_playwright())) if not ok]
    if missing:
        if os.environ.get("CI") == "true":
            pytest.fail(f"{', '.join(missing)} must be installed when CI=true (.ci/run installs them)")
        pytest.skip(f"{', '.join(missing)} not installed")


def _has_playwright() -> bool:
    try:
        import playwright  # noqa: F401, PLC0415
    except ImportError:
        return False
    return True


class Lab:
    """The service's URL and a worker process the tests may start once."""

    def __init__(self, url: str, tmp):
        self.url, self.tmp, self.worker = url, tmp, None

    def submit(self, spec: dict, sweep: dict | None = None) -> dict:
        res = httpx.post(self.url + "/api/v1/experiments", json={"spec": spec, "sweep": sweep}, headers=SUBMIT,
                         timeout=60)
        res.raise_for_status()
        return res.json()

    def api(self, path: str, **params):
        res = httpx.get(self.url + "/api/v1" + path, params=params, headers=SUBMIT, timeout=60)
        res.raise_for_status()
        return res.json()

    def start_worker(self) -> None:
        if self.worker is None:
            env = dict(os.environ, BEACON_TOKEN="wrk-token", BEACON_THREADS="1")
            self.worker = subprocess.Popen(
                [sys.executable, "-m", "worker", "serve", "--api", self.url, "--worker-id", "ui-worker",
                 "--work-dir", str(self.tmp / "work"), "--heartbeat", "0.5", "--group", "1"],
                env=env, stdout=subprocess.DEVNULL, stderr=open(self.tmp / "worker.log", "w"))  # noqa: SIM115
            self.worker.outlives_its_test = True  # the module's worker: stopped by the lab fixture

    def stop_worker(self) -> None:
        if self.worker is not None:
            stop_processes(self.worker, grace=30)
            self.worker = None

    def wait_finished(self, experiment_id: int, timeout: float = 600) -> list[dict]:
        """The experiment's runs once every one has finished (the worker started if not yet)."""
        self.start_worker()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            runs = self.api(f"/experiments/{experiment_id}")["runs"]
            if all(r["state"] in ("succeeded", "failed", "cancelled") for r in runs):
                return runs
            if self.worker.poll() is not None:
                raise RuntimeError("worker exited: " + (self.tmp / "worker.log").read_text()[-3000:])
            time.sleep(0.5)
        raise TimeoutError(f"experiment {experiment_id} did not finish in {timeout} s")


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ui-lab")
    with running_service(f"sqlite:///{tmp / 'lab.db'}", tmp / "art", BEACON_ANONYMOUS_READ="true") as (url, _proc):
        lab = Lab(url, tmp)
        try:
            yield lab
        finally:
            lab.stop_worker()


@pytest.fixture(scope="module")
def browser():
    require_browser()
    from playwright.sync_api import sync_playwright  # noqa: PLC0415 (only where Chromium is)

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


def sign_in(page, base: str, token: str = "sub-token") -> None:
    page.goto(base + "/ui/sign-in")
    page.fill("#token", token)
    page.click("#sign-in-submit")
    page.wait_for_selector("#sign-out")
