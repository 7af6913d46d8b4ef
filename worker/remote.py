"""The commands that talk to a service: ``submit``, ``maps upload|list``, ``runs list|show|
error-map``. ``--api`` and ``--token`` default to ``BEACON_API`` / ``BEACON_TOKEN``, then to
the local service ``beacon-lab up`` started (``worker.local``). A service that refuses the
connection is reported at once with the command that starts one; one that answers with
errors or times out is retried, counted down on one line.

Nothing here imports torch, rerun or scikit-learn: these commands answer in well under a
second (``benchmarks/cli_latency.py``)."""

from __future__ import annotations

import hashlib
import re
import sys
import time
from pathlib import Path

import httpx
import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from beaconlib import BeaconLabError, JobState, load_map, map_format_of, parse_nbp, parse_value
from worker.client import AuthRefused, ClientError, Paths, ServiceClient
from worker.console import Ticker, err, fail, fmt, out, show_table
from worker.local import default_api, default_token
from worker.specfile import SpecFileError, names_a_file, read_spec_file, validate, with_overrides
from worker.sweep import sweep_specs  # torch-free: submit validates every point of a sweep

API_HELP = "service URL (default: $BEACON_API, else the local service of `beacon-lab up`, else 127.0.0.1:8000)"
TOKEN_HELP = "bearer token (default: $BEACON_TOKEN, else the local service's submit token)"
maps = typer.Typer(add_completion=False, help="Floor plans stored in the service.", no_args_is_help=True)
runs = typer.Typer(add_completion=False, help="Runs stored in the service.", no_args_is_help=True)


def connect(api: str | None, token: str | None, retry_seconds: float = 20.0) -> ServiceClient:
    ticker = Ticker(1.0)

    def on_retry(problem: str, left: float) -> None:
        if ticker.due():
            err.print(f"service at {base} not answering ({problem}); retrying for {max(left, 0):.0f} s",
                      highlight=False)

    base = default_api(api)
    probe(base)
    return ServiceClient(base, default_token(token), retry_seconds=retry_seconds, on_retry=on_retry)


def probe(base: str) -> None:
    """Nothing listening at ``base``: say so at once (exit 1) with what starts a service,
    rather than retrying a refused connection. Other problems are left to the retries."""
    try:
        httpx.get(base.rstrip("/") + Paths.HEALTH, timeout=5)
    except httpx.ConnectError:
        fail(f"no Beacon Lab service answers at {base} (connection refused): start one with `beacon-lab up`, "
             "or give --api / BEACON_API", 1)
    except httpx.HTTPError:
        pass


def guarded(fn):
    """Run ``fn(client)``: a refused token exits 3, an unreachable or refusing service 1."""
    def wrapper(client: ServiceClient, *args, **kwargs):
        try:
            return fn(client, *args, **kwargs)
        except AuthRefused as exc:
            fail(str(exc), 3)
        except (ClientError, OSError) as exc:
            fail(str(exc), 1)
        finally:
            client.close()
    return wrapper


# -- maps --------------------------------------------------------------------------------------
MAP_NAME = re.compile(r"[^A-Za-z0-9._-]+")


# the service's formats (POST /maps/upload) and the JSON map format (POST /maps), by file ending
MAP_FORMATS = ("nbp", "json", "svg", "dxf", "occ", "png")


def map_format(path: Path, given: str | None) -> str:
    """``--format``, else the one the file's ending names; an unknown one is a one-line error."""
    if given is not None:
        if given not in MAP_FORMATS:
            fail(f"--format {given!r}: one of {', '.join(MAP_FORMATS)}")
        return given
    found = map_format_of(Path(path).name)
    if found is None:
        fail(f"{path}: no map format for the ending {Path(path).suffix or '(none)'!r}; give --format "
             f"({', '.join(MAP_FORMATS)})")
    return found


def upload_map(client: ServiceClient, path: Path, name: str | None = None, format: str | None = None,
               scale: float | None = None) -> dict:
    """Upload the map file at ``path``: NBP text and the JSON map format are checked here first
    (errors name its line) and sent as JSON; drawings (SVG, DXF), occupancy grids and PNG
    masks go to ``POST /maps/upload`` as they are, with ``scale``. With no ``name``, the
    file's stem and the first 8 hex digits of its content's SHA-256, so the same file
    uploaded again is the map already stored."""
    path = Path(path)
    if not path.is_file():
        fail(f"{path}: no such map file")
    format = map_format(path, format)
    if scale is not None and not scale > 0:
        fail(f"--scale {scale:g}: must be a positive number")
    if scale is not None and format == "json":
        fail("--scale: a JSON map is in map units already")
    plan = None
    if format in ("nbp", "json"):
        try:
            if format == "json":
                plan = load_map(path)
            else:
                plan = parse_nbp(path.read_text(errors="replace"), name=path.stem,
                                 **({"scale": scale} if scale is not None else {}))
        except BeaconLabError as exc:
            fail(exc.message if exc.field == "map" else f"{path}: {exc}")
    named = name is not None
    if not named:
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:8]
        name = f"{MAP_NAME.sub('-', Path(path).stem).strip('-') or 'map'}-{digest}"
        if name[0].isdigit():
            name = "m" + name
    if plan is not None:
        res = client.send("POST", Paths.MAPS, json={**plan.to_dict(), "name": name})
    else:
        params = {"name": name, "format": format, **({"scale": scale} if scale is not None else {})}
        with path.open("rb") as f:
            res = client.send("POST", Paths.MAP_UPLOAD, params=params, files={"file": (path.name, f)})
    if res.status_code == 409 and not named:  # the name holds the content's hash: this very file
        return client.request("GET", Paths.map(name)).json()
    if res.status_code == 409:
        fail(f"a map named {name!r} is stored already; choose another --name")
    if res.status_code == 422:
        fail(f"{path}: the service refused the map: {_problems(res)}")
    return client.checked(res, "POST", Paths.MAPS).json()


@maps.command("upload")
def maps_upload(file: Path = typer.Argument(..., help="a map: NBP .txt, JSON, SVG, DXF, occupancy grid or PNG mask"),
                name: str = typer.Option(None, help="the stored name (default: the file's stem and content hash)"),
                format: str = typer.Option(None, "--format", help=f"one of {', '.join(MAP_FORMATS)} (default: from "
                                           "the file's ending: .txt nbp, .json, .svg, .dxf, .occ, .png)"),
                scale: float = typer.Option(None, help="map units per drawing unit (nbp: "
                                            "1/1000, svg: 1/1000, dxf: 1), per grid cell (occ: 1) or per pixel "
                                            "(png: required)"),
                api: str = typer.Option(None, envvar="BEACON_API", help=API_HELP),
                token: str = typer.Option(None, envvar="BEACON_TOKEN", help=TOKEN_HELP)):
    """Store a floor plan in the service; a spec then names it by its name or id."""
    stored = guarded(upload_map)(connect(api, token), file, name, format, scale)
    out.print(f"map {stored['id']}: {stored['name']} ({stored['num_walls']} walls, {stored['num_sites']} sites)")


@maps.command("list")
def maps_list(api: str = typer.Option(None, envvar="BEACON_API", help=API_HELP),
              token: str = typer.Option(None, envvar="BEACON_TOKEN", help=TOKEN_HELP)):
    """The stored floor plans."""
    page = guarded(lambda c: c.request("GET", Paths.MAPS, params={"limit": 500}).json())(connect(api, token))
    for m in page["items"]:
        out.print(f"{m['id']:>4}  {m['name']:<32} {m['width']:g} x {m['height']:g}  {m['num_walls']} walls  "
                  f"{m['num_sites']} sites{'  (built-in)' if m['builtin'] else ''}", highlight=False)


# -- runs --------------------------------------------------------------------------------------
def _run_row(r: dict) -> dict:
    return {"run": r["id"], "method": r["method"], "state": r["state"], "rmse": r.get("rmse"),
            "max_error": r.get("max_error"), "num_beacons": r.get("num_beacons")}


def survey_numbers(client: ServiceClient, runs: list[dict]) -> dict[int, dict]:
    """run id -> metrics of each succeeded survey run among ``runs`` (a survey's numbers are
    per method, in metres: the list's RMSE column has none of them)."""
    return {r["id"]: client.request("GET", Paths.run(r["id"])).json().get("metrics") or {}
            for r in runs if r.get("kind") == "survey" and r["state"] == JobState.SUCCEEDED}


UNITS = {"map": "map units (the built-in maps are 1 wide)", "m": "metres"}


def runs_table(title: str, runs: list[dict], surveys: dict[int, dict]) -> Table:
    """Runs with their map, sweep point (a column only where a run has one), state and
    numbers with their unit: a localization's in map units, a survey's best method's RMSE in
    metres. Fits 80 columns without a sweep point."""
    rows, units = [], set()
    for r in runs:
        point = ", ".join(f"{k}={v}" for k, v in (r.get("sweep_point") or {}).items())
        method, rmse, worst, unit = r["method"], r.get("rmse"), r.get("max_error"), "map"
        if r.get("kind") == "survey":
            m = surveys.get(r["id"], {})
            best = min((k for k in m if k.endswith("_rmse") and m[k] is not None), key=lambda k: m[k], default=None)
            rmse, worst, unit = (m[best] if best else None), None, "m"
            if best:
                method = f"{method} (best: {best[:-5]})"
        if rmse is None and worst is None:
            unit = "-"
        units.add(unit)
        rows.append((str(r["id"]), str(r.get("map", "-")), method, point or "-", r["state"], fmt(rmse), fmt(worst),
                     unit, fmt(r.get("num_beacons"))))
    swept = any(row[3] != "-" for row in rows)
    told = "; ".join(f"{u}: {UNITS[u]}" for u in sorted(units) if u in UNITS)
    table = Table(title=title, caption=f"lower is better{'; ' + told if told else ''}", caption_justify="left")
    columns = (("run", True), ("map", False), ("method", False), ("sweep point", False), ("state", False),
               ("RMSE", True), ("max", True), ("unit", False), ("beacons", True))
    for name, right in columns:
        if name == "sweep point" and not swept:
            continue
        table.add_column(name, justify="right" if right else "left",
                         **({"overflow": "fold"} if name in ("map", "method", "sweep point") else {"no_wrap": True}))
    for row in rows:
        table.add_row(*(v for i, v in enumerate(row) if i != 3 or swept))
    return table


@runs.command("list")
def runs_list(experiment: int = typer.Option(None, help="only this experiment's runs"),
              limit: int = typer.Option(50, min=1, max=500, help="at most this many, the newest"),
              api: str = typer.Option(None, envvar="BEACON_API", help=API_HELP),
              token: str = typer.Option(None, envvar="BEACON_TOKEN", help=TOKEN_HELP)):
    """Runs, newest first, with their map, sweep point, state and headline numbers (with units)."""
    params = {"limit": limit, "order_by": "-id", **({"experiment_id": experiment} if experiment else {})}

    def listed(c: ServiceClient):
        items = c.request("GET", Paths.RUNS, params=params).json()["items"]
        return items, survey_numbers(c, items)

    items, surveys = guarded(listed)(connect(api, token))
    show_table(runs_table("runs, newest first", items, surveys))


@runs.command("error-map")
def runs_error_map(run_id: int = typer.Argument(...),
                   out_file: Path = typer.Option(None, "--out", "-o", help="default: run-<id>-error-map.png"),
                   api: str = typer.Option(None, envvar="BEACON_API", help=API_HELP),
                   token: str = typer.Option(None, envvar="BEACON_TOKEN", help=TOKEN_HELP)):
    """Save a finished run's error map as a PNG (colour bar, scale and channel legend)."""
    save_picture(run_id, "error-map", "png", out_file or Path(f"run-{run_id}-error-map.png"), "error map", api, token)


def save_picture(run_id: int, call: str, kind: str, out_file: Path, what: str, api, token) -> None:
    """``GET /runs/{id}/{call}?format={kind}`` written to ``out_file``."""
    res = guarded(lambda c: c.request("GET", Paths.run(run_id, call), params={"format": kind}))(connect(api, token))
    try:
        out_file.write_bytes(res.content)
    except OSError as exc:
        fail(f"--out {out_file}: cannot be written ({exc.strerror or type(exc).__name__})")
    out.print(f"run {run_id}: {what} written to {out_file}")


@runs.command("install-sheet")
def runs_install_sheet(run_id: int = typer.Argument(...),
                       out_file: Path = typer.Option(None, "--out", "-o", help="a .csv (the list) or .png (the plan "
                                                     "with numbered markers); default: run-<id>-install-sheet.csv"),
                       api: str = typer.Option(None, envvar="BEACON_API", help=API_HELP),
                       token: str = typer.Option(None, envvar="BEACON_TOKEN", help=TOKEN_HELP)):
    """Save a finished run's install sheet: the beacons to mount, numbered, with position and channel."""
    out_file = out_file or Path(f"run-{run_id}-install-sheet.csv")
    kind = "png" if out_file.suffix.lower() == ".png" else "csv"
    if out_file.suffix.lower() not in (".png", ".csv"):
        fail(f"--out {out_file}: an install sheet is a .csv or a .png file")
    save_picture(run_id, "install-sheet", kind, out_file, "install sheet", api, token)


# -- submit ------------------------------------------------------------------------------------
def parse_sweeps(items: list[str]) -> dict:
    sweeps = {}
    for item in items or []:
        key, sep, values = item.partition("=")
        if not sep or not key:
            fail(f"--sweep {item!r}: expected PATH=V1,V2")
        sweeps[key] = [parse_value(v) for v in values.split(",")]
    return sweeps


def _problems(res) -> str:
    try:
        details = res.json()["detail"]
    except (ValueError, KeyError, TypeError):
        return res.text[:300]
    if isinstance(details, list):
        return "; ".join(f"{'.'.join(str(p) for p in d.get('loc', [])[1:]) or 'body'}: {d.get('msg')}" for d in details)
    return str(details)


def upload_dataset(client: ServiceClient, folder: Path) -> dict:
    """Upload a survey in the common CSV shape (``folder``/points.csv and transmitters.csv),
    named by the folder and the first 8 hex digits of the two files' SHA-256, so the same
    files uploaded again are the dataset already stored."""
    files = {part: folder / f"{part}.csv" for part in ("points", "transmitters")}
    digest = hashlib.sha256(b"".join(f.read_bytes() for f in files.values())).hexdigest()[:8]
    name = f"{MAP_NAME.sub('-', folder.resolve().name).strip('-') or 'survey'}-{digest}"
    if name[0].isdigit():
        name = "d" + name
    existing = client.send("GET", Paths.dataset(name))
    if existing.status_code == 200:
        return existing.json()
    with files["points"].open("rb") as points, files["transmitters"].open("rb") as transmitters:
        res = client.send("POST", Paths.DATASETS, params={"name": name, "format": "csv"},
                          files={"points": ("points.csv", points), "transmitters": ("transmitters.csv", transmitters)})
    if res.status_code == 422:
        fail(f"{folder}: the service refused the dataset: {_problems(res)}")
    return client.checked(res, "POST", Paths.DATASETS).json()


def submit_spec(client: ServiceClient, spec_path: Path, data: dict, sweeps: dict, priority: int, wait: bool,
                poll: float) -> None:
    survey = data.get("survey") if isinstance(data.get("survey"), dict) else {}
    folder = survey.get("dataset")
    if (
        isinstance(folder, str)
        and (Path(folder) / "points.csv").is_file()
        and (Path(folder) / "transmitters.csv").is_file()
    ):
        stored = upload_dataset(client, Path(folder))
        err.print(f"uploaded survey {shown(folder)} as {stored['name']!r} (dataset {stored['id']})", highlight=False)
        data = {**data, "survey": {**survey, "dataset": stored["name"]}}
    local_map = data.get("map")
    if names_a_file(local_map) and Path(local_map).is_file():
        stored = upload_map(client, Path(local_map))
        err.print(f"uploaded map {shown(local_map)} as {stored['name']!r} (map {stored['id']})", highlight=False)
        data = {**data, "map": stored["name"]}
    res = client.send("POST", Paths.EXPERIMENTS, json={"spec": data, "sweep": sweeps or None,
                                                            "priority": priority})
    if res.status_code == 422:
        fail(f"{spec_path}: the service refused the spec: {_problems(res)}")
    experiment = client.checked(res, "POST", Paths.EXPERIMENTS).json()
    try:
        out.print(f"experiment {experiment['id']}: {len(experiment['runs'])} run(s) queued", highlight=False)
        if wait:
            experiment = follow(client, experiment["id"], poll)
    except KeyboardInterrupt:
        if wait:  # the jobs are the service's now: say so, and how to cancel them
            err.print(f"stopped following; experiment {experiment['id']} goes on in the service. "
                      f"Follow it: beacon-worker runs list --experiment {experiment['id']}; cancel it: "
                      f"beacon-worker cancel --experiment {experiment['id']}", highlight=False, soft_wrap=True)
        raise typer.Exit(130) from None
    show_table(runs_table(f"experiment {experiment['id']}", experiment["runs"],
                         survey_numbers(client, experiment["runs"]) if wait else {}))
    if wait and any(r["state"] != JobState.SUCCEEDED for r in experiment["runs"]):
        raise typer.Exit(1)


def submit(
    spec: Path = typer.Argument(..., help="spec file (JSON or YAML)"),
    preset: str = typer.Option(None, help="smoke, quick or paper: the spec's top-level preset"),
    set_: list[str] = typer.Option(None, "--set", help="PATH=VALUE, e.g. training.iterations=2000 (repeatable)"),
    sweep: list[str] = typer.Option(None, help="PATH=V1,V2 (JSON values), repeatable: one run per combination"),
    priority: int = typer.Option(0),
    wait: bool = typer.Option(False, help="follow progress to the end and print the run table"),
    poll: float = typer.Option(2.0),
    retry_seconds: float = typer.Option(20.0, help="keep retrying an unreachable service this long"),
    api: str = typer.Option(None, envvar="BEACON_API", help=API_HELP),
    token: str = typer.Option(None, envvar="BEACON_TOKEN", help=TOKEN_HELP),
):
    """Submit a spec to the service (a local map file or survey folder it names is uploaded
    first). A spec file's ``sweep`` section, or a whole ``{spec, sweep}`` body
    (examples/studies/), is a sweep as ``--sweep`` is; ``--sweep`` adds to it."""
    try:
        data, section = read_spec_file(spec)
        data = with_overrides(data, preset, set_ or ())
        sweeps = {**(section or {}), **parse_sweeps(sweep)}
        if sweeps:
            sweep_specs(data, sweeps, spec)  # every point checked here, one line for the first bad one
        else:
            validate(data, spec)  # here first: the same one-line errors as a local run
    except SpecFileError as exc:
        fail(str(exc))
    guarded(submit_spec)(connect(api, token, retry_seconds), spec, data, sweeps, priority, wait, poll)


def shown(path: str | Path) -> str:
    """``path`` as typed from here: relative below the working directory, else as it is."""
    path = Path(path)
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def follow(client: ServiceClient, experiment_id: int, poll: float) -> dict:
    """Poll the experiment until every run is final: a progress bar on a terminal, a plain
    line every few seconds otherwise."""
    live = sys.stderr.isatty()
    ticker = Ticker(5.0)
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=err, disable=not live) as progress:
        task = progress.add_task(f"experiment {experiment_id}", total=1.0)
        while True:
            exp = client.request("GET", Paths.experiment(experiment_id)).json()
            states = [JobState(r["state"]) for r in exp["runs"]]
            done = sum(1.0 if s.final else r["progress"] for s, r in zip(states, exp["runs"], strict=True))
            progress.update(task, completed=done / max(len(states), 1))
            if not live and ticker.due():
                counts = ", ".join(f"{sum(s == k for s in states)} {k}" for k in JobState if k in states)
                err.print(f"experiment {experiment_id}: {100 * done / max(len(states), 1):.0f}% ({counts})",
                          highlight=False)
            if all(s.final for s in states):
                return exp
            time.sleep(poll)
