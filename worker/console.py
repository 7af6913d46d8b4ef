"""What the command lines print: one-line errors on stderr (never wrapped, whatever the
terminal's width), tables of runs, and plain progress lines when stderr is no terminal."""

from __future__ import annotations

import os
import shlex
import sys
import time
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

err = Console(stderr=True, soft_wrap=True)
out = Console(soft_wrap=True)

SUMMARY_METRICS = ("rmse", "max_error", "mean_error", "median_error", "p90_error", "num_beacons", "best_k")


def fail(message: str, code: int = 2):
    """``error: <message>`` as one line on stderr, then exit with ``code`` (2: bad input,
    3: the token, 1: the run or the service)."""
    err.print(f"[bold red]error:[/] {' '.join(str(message).split())}", highlight=False, markup=True)
    raise typer.Exit(code)


def fmt(value) -> str:
    """A number as a table shows it: integers (beacon counts: JSON may carry them as 494.0)
    as integers, other floats to 4 decimals; None as '-'."""
    if value is None:
        return "-"
    if isinstance(value, float):
        if value.is_integer() and abs(value) < 1e15 and value != 0:
            return str(int(value))
        return f"{value:.4f}"
    return str(value)


def show_table(table: Table, console: Console | None = None) -> None:
    """A table on a terminal, fitted to its width (rich folds a long cell inside its column,
    never a number); piped or redirected, one record per line (``column: value`` joined by
    two spaces, under the title), so a number is never cut across lines and ``grep`` finds a
    whole row. An empty table says so."""
    console = console or out
    rows = len(table.rows)
    if console.is_terminal:
        console.print(table)
        if not rows:
            console.print("  (none)", highlight=False)
        return
    title = str(table.title) if table.title else ""
    if title:
        console.print(f"{title}:", highlight=False, soft_wrap=True)
    cells = [list(column.cells) for column in table.columns]
    for i in range(rows):
        console.print("  " + "  ".join(f"{column.header}: {cells[c][i]}" for c, column in enumerate(table.columns)),
                      highlight=False, soft_wrap=True, markup=False)
    if not rows:
        console.print("  (none)", highlight=False)
    if table.caption:
        console.print(f"  ({table.caption})", highlight=False, soft_wrap=True)


def metrics_table(title: str, rows: list[dict]) -> Table:
    table = Table(title=title)
    keys = [k for k in ("run", "method", "state", *SUMMARY_METRICS) if any(k in r for r in rows)]
    for k in keys:
        table.add_column(k, justify="right" if k not in ("run", "method", "state") else "left",
                         overflow="fold")
    for r in rows:
        table.add_row(*[fmt(r.get(k)) for k in keys])
    return table


def result_table(title: str, result: dict, method: str | None = None) -> Table:
    """A run's summary: for a survey run, a row per method (errors in the map's units on the
    real test points), else the run's metrics with its method label (the spec's
    ``method_label``, as the service's pages and tables give it: a spec's name may say
    otherwise after a ``--set``)."""
    methods = (result.get("survey") or {}).get("methods")
    if not methods:
        return metrics_table(title, [{"run": title, **({"method": method} if method else {}), **result["metrics"]}])
    table = Table(title=f"{title}: error on the test points")
    stats = [
        k for k in ("mean", "median", "rmse", "p75", "p95", "floor_hit_rate") if any(k in m for m in methods.values())
    ]
    for k in ("method", *stats):
        table.add_column(k, justify="left" if k == "method" else "right")
    for name, m in methods.items():
        table.add_row(name, *[fmt(m.get(k)) for k in stats])
    return table


def has_display() -> bool:
    """A desktop the native Rerun viewer can open a window on."""
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_command(recording: str | Path) -> str:
    """The command that opens ``recording`` here: this environment's ``rerun`` (not on PATH
    unless the venv is activated), as a native window where there is a display, else as the
    web viewer on this machine only (it prints the address to open, http://127.0.0.1:9090)."""
    rerun = Path(sys.executable).with_name("rerun")
    program = shlex.quote(str(rerun)) if rerun.exists() else "rerun"
    if not has_display():
        program += " --web-viewer --bind 127.0.0.1"
    return f"{program} {shlex.quote(str(recording))}"


class Ticker:
    """A plain line every ``every`` seconds at most (for logs and pipes, where a live
    progress bar would print nothing readable)."""

    def __init__(self, every: float = 5.0):
        self.every, self.last = every, float("-inf")

    def due(self) -> bool:
        now = time.monotonic()
        if now - self.last < self.every:
            return False
        self.last = now
        return True
