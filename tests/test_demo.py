"""`make demo` (examples/demo.py) as a new user meets it, with real processes: output that is
not a terminal, an 80-column table, commands that work when printed, and Ctrl-C (#17).

The demo runs from the repository root like `make demo`, but with its output folder in
tmp_path (DEMO_OUT) and shortened to seconds of training (DEMO_ITERATIONS). Its full-length
wall time is benchmarks/demo_time.py's figure (#23)."""

from __future__ import annotations

import importlib.util
import os
import queue
import re
import shlex
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from worker.console import has_display

pytestmark = pytest.mark.slow  # real service and worker processes

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "examples" / "demo.py"
LABELS = ("learned (k=8)", "grid(8)", "perimeter(8)")
PROGRESS = re.compile(r"^\[\s*\d+ s\] run (\d+) (.+?)\s+(queued|running|succeeded|failed|cancelled)\s+(\S.*)$")
URL = re.compile(r"http://127\.0\.0\.1:(\d+)")


def demo_env(out: Path, iterations: int) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("DEMO_", "BEACON_")) and k not in ("FORCE_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE")}
    return dict(env, COLUMNS="80", DEMO_OUT=str(out), DEMO_ITERATIONS=str(iterations))


def table_lines(lines: list[str]) -> list[str]:
    start = next(i for i, line in enumerate(lines) if "Beacon Lab demo" in line)
    end = next(i for i in range(start, len(lines)) if lines[i].startswith("└"))
    return lines[start:end + 1]


def leftover_processes(marker: str) -> list[str]:
    """Command lines (from /proc) that name ``marker``: the demo's worker names its work dir."""
    found = []
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if marker in cmdline:
            found.append(cmdline)
    return found


def job_states(db: Path) -> list[str]:
    with sqlite3.connect(db) as conn:
        return [state for (state,) in conn.execute("SELECT state FROM jobs ORDER BY id")]


def assert_stopped(stdout: str, out: Path) -> None:
    port = URL.search(stdout).group(1)
    with pytest.raises(httpx.TransportError):
        httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2)
    if Path("/proc/self").exists():
        assert leftover_processes(str(out / "work")) == []


def test_demo_without_a_terminal_shows_progress_and_an_80_column_table(tmp_path):
    # 1,000 iterations: long enough that the 1 s polls see each run training (at 200 an idle
    # machine could go from building to done between two polls, and the stage went unseen)
    out = (tmp_path / "demo-out").resolve()
    started = time.monotonic()
    proc = subprocess.run([sys.executable, str(DEMO)], cwd=ROOT, env=demo_env(out, 1000), stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=300)
    took = time.monotonic() - started
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()

    # progress while it runs, before the table
    title = next(i for i, line in enumerate(lines) if "Beacon Lab demo" in line)
    progress = [m for line in lines[:title] if (m := PROGRESS.match(line))]
    assert {m.group(2) for m in progress} == set(LABELS)
    assert any(m.group(3) == "running" for m in progress)
    assert sum(m.group(3) == "succeeded" for m in progress) == 3
    stages = {m.group(4).split(" ")[0] for m in progress}  # each stage named as it starts
    assert {"waiting", "building", "training", "done"} <= stages, stages

    # the table: 80 columns, one row a method, told apart by label, numbers with 4 decimals
    table = table_lines(lines)
    assert all(len(line) <= 80 for line in table), "\n".join(table)
    rows = [line for line in table if line.startswith("│")]
    assert len(rows) == 3
    rmse = {}
    for label in LABELS:
        (row,) = [r for r in rows if f" {label} " in r]
        assert "succeeded" in row
        numbers = re.findall(r"\b\d+\.\d{4}\b", row)
        assert len(numbers) == 2, row  # RMSE, max error
        assert re.search(r"\b\d+%( near)?", row), row  # the RMSE against chance
        rmse[label] = (float(numbers[0]), "*" in row)
    best = min(rmse, key=lambda k: rmse[k][0])
    assert [label for label, (_, marked) in rmse.items() if marked] == [best]  # the best marked, alone
    after = lines[lines.index(table[-1]) + 1:]
    caption = " ".join(" ".join(after[:after.index("")]).split())  # up to the blank line after it
    assert "map units" in caption and "lower is better" in caption and "seed 0" in caption and "preset" in caption
    assert "Chance (always answering the centre): 0.35" in caption

    # what is printed works when printed: the venv's rerun on a file that is there; no
    # service URL once the service has stopped; the worker's shutdown log stays in its log
    commands = [shlex.split(line.split("recording:", 1)[1]) for line in lines if "recording:" in line]
    assert len(commands) == 3
    venv_rerun = Path(sys.executable).parent / "rerun"
    for command in commands:
        rerun, recording = (Path(os.path.join(ROOT, part)) for part in (command[0], command[-1]))
        assert command[1:-1] == ([] if has_display() else ["--web-viewer", "--bind", "127.0.0.1"]), command
        assert os.path.abspath(rerun) == os.path.abspath(venv_rerun) and os.access(rerun, os.X_OK), command
        assert recording.is_file() and recording.stat().st_size > 0 and recording.is_relative_to(out)
    # one picture a run, titled, all on one colour scale (drawn by the service: tests/service)
    pictures = [Path(os.path.join(ROOT, line.split("picture:", 1)[1].strip())) for line in lines if "picture:" in line]
    assert len(pictures) == 3 and all(p.read_bytes()[:4] == b"\x89PNG" for p in pictures)
    assert any("one colour scale for all" in line for line in lines)
    service_url = URL.search(proc.stdout).group(0)
    first_url = next(i for i, line in enumerate(lines) if service_url in line)
    assert first_url < title and all(service_url not in line for line in lines[first_url + 1:])
    verdict = [line for line in lines if line.startswith("the learned placement")]
    assert len(verdict) == 1 and ("wins here" in verdict[0]) == (best == "learned (k=8)")
    assert "leaderboard" not in proc.stdout
    assert "draining" not in proc.stdout + proc.stderr and "signal 15" not in proc.stdout + proc.stderr
    assert "draining" in (out / "worker.log").read_text()
    assert any(str(out / "worker.log") in line for line in lines[title:])
    assert job_states(out / "beacon-lab.db") == ["succeeded"] * 3
    assert_stopped(proc.stdout, out)
    print(f"demo took {took:.0f} s")


def test_ctrl_c_cancels_the_demos_jobs_and_stops_cleanly(tmp_path):
    out = (tmp_path / "demo-out").resolve()
    # a stale database of an earlier demo with a job left queued: the demo must not run it
    out.mkdir()
    (out / ".beacon-lab-demo").write_text("")
    (out / "beacon-lab.db").write_text("not a database")
    (out / "run-9-stale.rrd").write_text("stale")
    (out / "keep.txt").write_text("not the demo's")
    # far more iterations than it gets to run: the first job is surely running when interrupted
    proc = subprocess.Popen([sys.executable, str(DEMO)], cwd=ROOT, env=demo_env(out, 100_000),
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue[str | None] = queue.Queue()
    seen: list[str] = []

    def read():
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()
    try:
        deadline = time.monotonic() + 150
        while True:  # until a job is running (the demo's own progress line says so)
            line = lines.get(timeout=max(0.1, deadline - time.monotonic()))
            assert line is not None, "the demo ended before a job ran:\n" + "".join(seen) + proc.stderr.read()
            seen.append(line)
            m = PROGRESS.match(line.rstrip("\n"))
            if m and m.group(3) == "running":
                break
        proc.send_signal(signal.SIGINT)
        code = proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    while (line := lines.get(timeout=10)) is not None:
        seen.append(line)
    stdout, stderr = "".join(seen), proc.stderr.read()

    assert code == 130, stdout + stderr
    assert "Traceback" not in stdout + stderr
    assert "KeyboardInterrupt" not in stdout + stderr
    assert [line for line in stdout.splitlines() if line.startswith("interrupted")] == ["interrupted: cancelled 3 jobs"]
    # read after the demo exited: nothing queued or running is left behind
    assert job_states(out / "beacon-lab.db") == ["cancelled"] * 3
    assert_stopped(stdout, out)
    # the start cleaned only the demo's own files
    assert (out / "keep.txt").read_text() == "not the demo's"
    assert not (out / "run-9-stale.rrd").exists()


def test_each_stage_is_named_with_the_rate_and_eta_while_training():
    """The stage a run is in, from what the service says of it (a clock given, no timing)."""
    spec = importlib.util.spec_from_file_location("demo", DEMO)
    demo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(demo)
    stages = demo.Stages({1: 3000, 2: 3000}, {1: False, 2: True})

    def run(i, state, progress):
        return {"id": i, "state": state, "progress": progress}

    assert stages.describe(run(1, "queued", 0.0), 0.0) == ("waiting for the worker", "")
    assert stages.describe(run(1, "running", 0.0), 1.0) == ("building the model", "")
    assert stages.describe(run(2, "running", 0.0), 1.0) == ("compiling", "")
    assert stages.describe(run(1, "running", 0.1), 2.0) == ("training", "300/3,000")
    assert stages.describe(run(1, "running", 0.2), 4.0) == ("training", "600/3,000, 150 it/s, ETA 16 s")
    assert stages.describe(run(1, "running", 1.0), 9.0) == ("evaluating the error map", "")
    assert stages.describe(run(1, "succeeded", 1.0), 10.0) == ("done", "")
