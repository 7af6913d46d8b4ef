"""The common survey CSV shape: a transmitters file (``id,x,y`` and optional ``z,floor``)
and a points file (``x,y``, optional ``z``, ``floor`` and ``group``, then one column per
transmitter id; a reading is dBm, and empty, ``100`` or ``NaN`` is "not heard", as in
UJIIndoorLoc). Other names for the coordinate columns (UJIIndoorLoc's ``LONGITUDE``,
``LATITUDE``, ``FLOOR``, ...) are given with ``columns``; columns to skip with ``ignore``.

Files are read row by row (``csv``), so a large survey is never held as text. Every bad
row is a one-line ``BeaconLabError`` naming the file, its line and the column: a coordinate
that is not a finite number, a reading outside [-130, 0] dBm, a transmitter column that
names no transmitter, a missing or repeated column or a short row. The costs are bounded
(``ReadLimits``: transmitters, columns, points, points x transmitters) as the rows come."""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from beaconlib.errors import BeaconLabError, LimitExceeded
from beaconlib.limits import LOCAL_LIMITS, ReadLimits
from beaconlib.survey.dataset import RSSI_RANGE, Survey, check_coordinates

NOT_HEARD = {"", "100", "nan", "NaN", "NAN"}
POINT_FIELDS = ("x", "y", "z", "floor", "group")


def _fail(path: Path, line: int, column: str, message: str):
    raise BeaconLabError("survey", f"{path} line {line}, column {column!r}: {message}")


def _number(path: Path, line: int, column: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        _fail(path, line, column, f"not a number: {text!r}")
    if not math.isfinite(value):
        _fail(path, line, column, f"must be a finite number, got {text!r}")
    return value


def _lines(f, path: Path, limits: ReadLimits):
    """The file's lines, a line past ``survey_line_chars`` refused before ``csv`` splits it
    (a megabyte of commas would be a list of a million fields)."""
    for number, line in enumerate(f, start=1):
        if len(line) > limits.survey_line_chars:
            raise LimitExceeded("survey", "survey_line_chars", f"{path} line {number}: longer than "
                                                               f"{limits.survey_line_chars} characters")
        yield line


def _repeated(path: Path, header: list[str]) -> None:
    """A header naming a column twice is refused (a dict of the row would keep the last)."""
    seen = set()
    for name in header:
        if name in seen:
            _fail(path, 1, name, "column named twice")
        seen.add(name)


def read_transmitters(path: str | Path, limits: ReadLimits = LOCAL_LIMITS
                      ) -> tuple[list[str], np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(ids, xy (T, 2), z or None, floor or None) from ``id,x,y[,z][,floor]``."""
    path = Path(path)
    ids, xy, z, floor = [], [], [], []
    seen: set[str] = set()
    with open(path, newline="") as f:
        reader = csv.DictReader(_lines(f, path, limits))
        fields = [name.strip() for name in reader.fieldnames or []]
        _repeated(path, fields)
        if len(fields) > limits.survey_columns:
            raise LimitExceeded("survey", "survey_columns", f"{path} line 1: {len(fields)} columns, more than "
                                                            f"{limits.survey_columns}")
        missing = {"id", "x", "y"} - set(reader.fieldnames or [])
        if missing:
            _fail(path, 1, sorted(missing)[0], "required column missing (id, x, y)")
        for row in reader:
            line = reader.line_num
            ident = (row["id"] or "").strip()
            if not ident:
                _fail(path, line, "id", "empty transmitter id")
            if ident in seen:
                _fail(path, line, "id", f"transmitter {ident!r} listed twice")
            if len(ids) == limits.survey_transmitters:
                raise LimitExceeded("survey", "survey_transmitters", f"{path} line {line}: more than "
                                                                     f"{limits.survey_transmitters} transmitters")
            seen.add(ident)
            ids.append(ident)
            xy.append([_number(path, line, c, row[c] or "") for c in ("x", "y")])
            if "z" in row:
                z.append(_number(path, line, "z", row["z"] or ""))
            if "floor" in row:
                floor.append(_number(path, line, "floor", row["floor"] or ""))
    if not ids:
        _fail(path, 2, "id", "no transmitters")
    return ids, np.array(xy, dtype=np.float64), np.array(z) if z else None, np.array(floor) if floor else None


def read_survey(points: str | Path, transmitters: str | Path, *, columns: dict[str, str] | None = None,
                ignore: Iterable[str] = (), group: str | None = None, limits: ReadLimits = LOCAL_LIMITS) -> Survey:
    """The survey of a points CSV and a transmitters CSV. ``columns`` maps ``x``, ``y``,
    ``z``, ``floor``, ``group`` to the file's own names; ``group`` (a string) names every
    point's group when the file has no group column (default: the file's stem)."""
    points = Path(points)
    names = {field: field for field in POINT_FIELDS} | dict(columns or {})
    ids, txy, tz, tfloor = read_transmitters(transmitters, limits)
    index = {t: i for i, t in enumerate(ids)}
    skip = set(ignore)
    xy, z, floor, groups, rows = [], [], [], [], []
    with open(points, newline="") as f:
        reader = csv.reader(_lines(f, points, limits))
        header = next(reader, None)
        if header is None:
            _fail(points, 1, "x", "empty file")
        header = [h.strip() for h in header]
        _repeated(points, header)
        if len(header) > limits.survey_columns:
            raise LimitExceeded("survey", "survey_columns", f"{points} line 1: {len(header)} columns, more than "
                                                            f"{limits.survey_columns}")
        most = min(limits.survey_points, limits.survey_cells // max(len(ids), len(header)))
        where = {h: i for i, h in enumerate(header)}
        for field in ("x", "y"):
            if names[field] not in where:
                _fail(points, 1, names[field], "required coordinate column missing")
        reserved = {names[f] for f in POINT_FIELDS}
        readings = [(i, h) for i, h in enumerate(header) if h not in reserved and h not in skip]
        for _, h in readings:
            if h not in index:
                _fail(points, 1, h, f"names no transmitter of {Path(transmitters).name}")
        has = {f: names[f] in where for f in ("z", "floor", "group")}
        for count, row in enumerate(reader):
            line = reader.line_num
            if count == most:  # blank rows count too: a file of newlines is bounded as well
                limit = "survey_points" if most == limits.survey_points else "survey_cells"
                raise LimitExceeded("survey", limit, f"{points} line {line}: more than {most} points"
                                    + ("" if limit == "survey_points" else f" of {max(len(ids), len(header))} columns"))
            if not any(cell.strip() for cell in row):
                continue
            if len(row) != len(header):
                _fail(points, line, header[min(len(row), len(header) - 1)],
                      f"{len(row)} values for {len(header)} columns")
            xy.append([_number(points, line, names[c], row[where[names[c]]]) for c in ("x", "y")])
            if has["z"]:
                z.append(_number(points, line, names["z"], row[where[names["z"]]]))
            if has["floor"]:
                floor.append(_number(points, line, names["floor"], row[where[names["floor"]]]))
            groups.append(row[where[names["group"]]].strip() if has["group"] else (group or points.stem))
            values = np.full(len(ids), np.nan)
            for i, h in readings:
                text = row[i].strip()
                if text in NOT_HEARD:
                    continue
                dbm = _number(points, line, h, text)
                if not RSSI_RANGE[0] <= dbm <= RSSI_RANGE[1]:
                    _fail(points, line, h, f"RSSI {dbm:g} dBm outside [{RSSI_RANGE[0]:g}, {RSSI_RANGE[1]:g}]")
                values[index[h]] = dbm
            rows.append(values)
    if not rows:
        _fail(points, 2, names["x"], "no measurement points")
    return check_coordinates(Survey(ids, txy, tz, tfloor, np.array(xy), np.array(z) if z else None,
                                    np.array(floor) if floor else None, np.array(groups, dtype=object),
                                    np.vstack(rows)))


def _cell(value: float) -> str:
    """A number as the reader reads it back exactly (``repr``: the shortest round trip)."""
    return repr(float(value))


def write_survey(survey: Survey, points: str | Path, transmitters: str | Path) -> None:
    """``survey`` as the generic CSV pair ``read_survey`` reads back to the same survey:
    transmitters ``id,x,y[,z][,floor]``; points ``x,y[,z][,floor],group`` then a column per
    transmitter in ``survey.transmitters`` order, not heard as an empty cell. Numbers are
    written as their shortest exact form, a row at a time. ``dropped`` is not part of the
    files. A transmitter id that is a points column's name (``x``, ``y``, ``z``, ``floor``,
    ``group``) cannot be a reading's column and is refused."""
    clash = sorted(set(survey.transmitters) & set(POINT_FIELDS))
    if clash:
        raise BeaconLabError("transmitters", f"transmitter id(s) {clash} are names of the points file's own "
                                             f"columns ({', '.join(POINT_FIELDS)}); rename them to write the survey")
    with open(transmitters, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        extra = [name for name, values in (("z", survey.transmitter_z), ("floor", survey.transmitter_floor))
                 if values is not None]
        writer.writerow(["id", "x", "y", *extra])
        for i, ident in enumerate(survey.transmitters):
            cells = [_cell(v) for v in survey.transmitter_xy[i]]
            cells += [_cell(values[i]) for values in (survey.transmitter_z, survey.transmitter_floor)
                      if values is not None]
            writer.writerow([ident, *cells])
    with open(points, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        extra = [name for name, values in (("z", survey.z), ("floor", survey.floor)) if values is not None]
        writer.writerow(["x", "y", *extra, "group", *survey.transmitters])
        for i in range(len(survey)):
            cells = [_cell(v) for v in survey.xy[i]]
            cells += [_cell(values[i]) for values in (survey.z, survey.floor) if values is not None]
            readings = ["" if not math.isfinite(v) else _cell(v) for v in survey.rssi[i]]
            writer.writerow([*cells, str(survey.group[i]), *readings])
