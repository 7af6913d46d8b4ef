"""The commands on what a service holds, beside ``submit``, ``maps`` and ``runs``:
``cancel``, ``retry``, ``show``, ``download``, ``leaderboard`` and ``datasets list|upload``.
Each is one or two REST calls (``docs/api.md``) with the same ``--api`` / ``--token``
defaults, one-line errors and exit codes as the others; none imports torch."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from beaconlib import protocol
from worker.client import Paths, ServiceClient
from worker.console import fail, fmt, out, show_table
from worker.remote import (
    API_HELP,
    TOKEN_HELP,
    connect,
    guarded,
    runs_table,
    upload_dataset,
)

datasets = typer.Typer(add_completion=False, help="Survey datasets stored in the service.", no_args_is_help=True)
API = typer.Option(None, "--api", envvar="BEACON_API", help=API_HELP)
TOKEN = typer.Option(None, "--token", envvar="BEACON_TOKEN", help=TOKEN_HELP)


def _answer(client: ServiceClient, method: str, path: str, what: str) -> dict:
    """The JSON answer; a 404 or 409 is the service's reason as a one-line error (exit 2)."""
    res = client.send(method, path)
    if res.status_code in (404, 409):
        try:
            reason = res.json().get("detail")
        except ValueError:
            reason = res.text[:300]
        fail(f"{what}: {reason}")
    return client.checked(res, method, path).json()


def cancel(run_ids: list[int] = typer.Argument(None, help="runs to cancel"),
           experiment: int = typer.Option(None, help="cancel every unfinished run of this experiment"),
           api: str = API, token: str = TOKEN):
    """Cancel runs: a queued one at once, a running one when its worker next checks in."""
    if not run_ids and experiment is None:
        fail("name runs to cancel, or --experiment N")

    def go(client: ServiceClient) -> None:
        if experiment is not None:
            exp = _answer(client, "POST", Paths.experiment(experiment, "cancel"), f"experiment {experiment}")
            out.print(f"experiment {experiment}: cancel requested for its unfinished runs", highlight=False)
            show_table(runs_table(f"experiment {experiment}", exp["runs"], {}))
        for run_id in run_ids or []:
            run = _answer(client, "POST", Paths.run(run_id, "cancel"), f"run {run_id}")
            note = "" if run["state"] == "cancelled" else " (its worker stops at its next heartbeat)"
            out.print(f"run {run_id}: {run['state']}{', cancel requested' if run['cancel_requested'] else ''}{note}",
                      highlight=False)

    guarded(go)(connect(api, token))


def retry(run_ids: list[int] = typer.Argument(..., help="failed or cancelled runs to queue again"),
          api: str = API, token: str = TOKEN):
    """Queue failed or cancelled runs again (from the start: no earlier checkpoint)."""
    def go(client: ServiceClient) -> None:
        for run_id in run_ids:
            run = _answer(client, "POST", Paths.run(run_id, "retry"), f"run {run_id}")
            out.print(f"run {run_id}: {run['state']} again", highlight=False)

    guarded(go)(connect(api, token))


def show(run_id: int = typer.Argument(...), api: str = API, token: str = TOKEN):
    """One run: its spec's set-up, state, numbers, error and files."""
    def go(client: ServiceClient):
        run = _answer(client, "GET", Paths.run(run_id), f"run {run_id}")
        files = client.request("GET", Paths.run(run_id, "artifacts")).json()
        return run, files

    run, files = guarded(go)(connect(api, token))
    spec = run.get("spec") or {}
    show_table(runs_table(f"run {run_id}: {spec.get('name', '')}", [run],
                         {run_id: run.get("metrics") or {}} if run.get("kind") == "survey" else {}))
    for key in ("experiment_id", "kind", "channels", "propagation", "attempts", "progress", "worker", "started_at",
                "finished_at"):
        if run.get(key) is not None:
            out.print(f"  {key:<13} {fmt(run[key])}", highlight=False)
    preset = (spec.get("training") or {}).get("preset")
    if preset:
        out.print(f"  {'preset':<13} {preset} ({(spec.get('training') or {}).get('iterations')} iterations)",
                  highlight=False)
    if run.get("error"):
        out.print(f"  {'error':<13} {run['error']}", highlight=False, soft_wrap=True)
    metrics = run.get("metrics") or {}
    if metrics:
        table = Table(title="metrics")
        table.add_column("metric")
        table.add_column("value", justify="right")
        for k, v in metrics.items():
            if isinstance(v, int | float | str | type(None)):
                table.add_row(k, fmt(v))
        show_table(table)
    placement_lines(run_id, metrics)
    if files:
        out.print("files (beacon-worker download " f"{run_id} NAME):", highlight=False)
        for f in files:
            out.print(f"  {f['name']:<24} {f['size']:>12,} bytes", highlight=False)


def placement_lines(run_id: int, metrics: dict) -> None:
    """What a localization run's placement answers, in words: its RMSE against chance and
    the bound, the worst single failure, and where its install sheet is."""
    rmse, chance, bound = metrics.get("rmse"), metrics.get("chance_rmse"), metrics.get("crlb_bound")
    if isinstance(rmse, int | float) and isinstance(chance, int | float) and chance > 0:
        verdict = "near chance" if rmse > 0.5 * chance else f"{rmse / chance:.0%} of chance"
        out.print(f"  {'vs chance':<13} RMSE {fmt(rmse)} against {fmt(chance)} for always answering the centre "
                  f"({verdict}); the information bound predicted {fmt(bound)}", highlight=False, soft_wrap=True)
    worst, none = metrics.get("failure_worst_rmse"), metrics.get("failure_none_rmse")
    if isinstance(worst, int | float) and isinstance(none, int | float):
        failing = "one fails" if not metrics.get("failure_k") else f"{int(metrics['failure_k'])} fail"
        out.print(f"  {failing:<13} worst RMSE {fmt(worst)}, mean {fmt(metrics.get('failure_mean_rmse'))} "
                  f"(none failed: {fmt(none)})", highlight=False, soft_wrap=True)
    if isinstance(bound, int | float):
        out.print(f"  {'install':<13} beacon-worker runs install-sheet {run_id} -o sheet.csv (or sheet.png)",
                  highlight=False, soft_wrap=True)


def download(
    run_id: int = typer.Argument(...),
    names: list[str] = typer.Argument(
        None, help=f"files (default: {protocol.RESULT_FILE} and {protocol.RECORDING_FILE})"
    ),
    out_dir: Path = typer.Option(Path("."), "--out", "-o", help="the folder to write them to"),
    api: str = API,
    token: str = TOKEN,
):
    """Save a run's files (its result, recording, error map...) as run-<id>-<name>."""
    wanted = names or [protocol.RESULT_FILE, protocol.RECORDING_FILE]
    if not out_dir.is_dir():
        fail(f"--out {out_dir}: no such folder")

    def go(client: ServiceClient) -> list[Path]:
        written = []
        for name in wanted:
            res = client.send("GET", Paths.run(run_id, f"artifacts/{name}"))
            if res.status_code == 404:
                fail(f"run {run_id} has no file {name!r} (beacon-worker show {run_id} lists them)")
            client.checked(res, "GET", Paths.run(run_id, f"artifacts/{name}"))
            dest = out_dir / f"run-{run_id}-{name}"
            try:
                dest.write_bytes(res.content)
            except OSError as exc:
                fail(f"--out {out_dir}: cannot be written ({exc.strerror or type(exc).__name__})")
            written.append(dest)
        return written

    for dest in guarded(go)(connect(api, token)):
        out.print(f"wrote {dest} ({dest.stat().st_size:,} bytes)", highlight=False)


def leaderboard(map: str = typer.Option(None, "--map", help="only this map (a name or id)"),
                channels: int = typer.Option(None, min=1, max=64),
                propagation: str = typer.Option(None, help="only this propagation preset"),
                api: str = API, token: str = TOKEN):
    """Each method's RMSE over seeds (mean ± std, map units, lower is better) per set-up."""
    params = {k: v for k, v in {"map": map, "channels": channels, "propagation": propagation}.items() if v is not None}

    def go(client: ServiceClient) -> list[dict]:
        res = client.send("GET", Paths.LEADERBOARD, params=params)
        if res.status_code == 404:
            fail(f"--map {map!r}: no such map")
        return client.checked(res, "GET", Paths.LEADERBOARD).json()

    rows = guarded(go)(connect(api, token))
    table = Table(title="leaderboard: RMSE in map units over seeds (lower is better)")
    for name in ("map", "channels", "preset", "protocol", "method", "runs", "seeds", "RMSE mean ± std", "beacons",
                 "best run"):
        table.add_column(name, overflow="fold")
    for r in rows:
        spread = "" if r["rmse_std"] is None else f" ± {r['rmse_std']:.4f}"
        table.add_row(r["map"], str(r["channels"]), r["training_preset"], r["protocol"], r["method"], str(r["runs"]),
                      str(r["seeds"]), f"{r['rmse_mean']:.4f}{spread}", fmt(r["num_beacons_mean"]),
                      f"{r['best_run_id']} ({r['best_rmse']:.4f})")
    show_table(table)
    if not rows:
        out.print("no succeeded localization runs yet", highlight=False)


@datasets.command("list")
def datasets_list(api: str = API, token: str = TOKEN):
    """The stored survey datasets."""
    page = guarded(lambda c: c.request("GET", Paths.DATASETS, params={"limit": 500}).json())(connect(api, token))
    if not page["items"]:
        out.print("no datasets yet: beacon-worker datasets upload FOLDER --name NAME", highlight=False)
    for d in page["items"]:
        out.print(f"{d['id']:>4}  {d['name']:<32} {d['format']:<6} {d['points']} points, {d['transmitters']} "
                  f"transmitters, {d['num_groups']} groups", highlight=False)


@datasets.command("upload")
def datasets_upload(folder: Path = typer.Argument(..., help="a folder with points.csv and transmitters.csv"),
                    api: str = API, token: str = TOKEN):
    """Store a survey (the CSV pair); a survey spec then names it by its name or id."""
    if not ((folder / "points.csv").is_file() and (folder / "transmitters.csv").is_file()):
        fail(f"{folder}: needs points.csv and transmitters.csv (docs/surveys.md)")
    stored = guarded(upload_dataset)(connect(api, token), folder)
    out.print(f"dataset {stored['id']}: {stored['name']} ({stored['points']} points, {stored['transmitters']} "
              "transmitters)", highlight=False)

