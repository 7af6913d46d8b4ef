"""The tetam BLE layout (Daniş et al., CC0): 12 receivers at known positions, one beacon held
still at surveyed points (fingerprint folders ``hst/set_*``) or carried along tracks with
ground truth (``trk/*.mbd``). The reciprocal case: the receivers are the survey's
"transmitters" and each time window of readings is one measurement point.

- ``cnf/tetam.dev``: ``Dongles:{"<mac>": [[x, y, z], colour, "<alias>"], ...}``;
- a fingerprint file ``<alias>_<x>_<y>_<z>.mbd.gz`` (gzip, or plain ``.mbd``): lines
  ``timestamp,receiver mac,beacon mac,rssi``, the beacon still at (x, y, z);
- a track ``*.mbd``: lines ``timestamp,receiver mac,beacon mac,rssi,x,y,z,<3x3 orientation>``.

A point's (or a track's) readings are cut into windows of ``window`` seconds from its first
reading; a window's sample is each receiver's mean RSSI in it (not heard: NaN) at the point,
or, on a track, at the mean ground-truth position of the window's readings. Files are read
line by line; a malformed line is a one-line error naming the file and the line. A reading
outside [-130, 0] dBm (the published set_1 has one, +62) is an error with ``strict``, and
otherwise left out and counted (``Survey.dropped``).

Costs are linear in the readings and bounded (``ReadLimits``): readings across all files,
receivers, points (windows), and each point's or track's time span; a window index is taken
to its rank among the distinct windows seen, so arrays are as long as the readings, however
far apart their timestamps lie."""

from __future__ import annotations

import gzip
import json
import math
import re
from array import array
from collections import defaultdict
from pathlib import Path

import numpy as np

from beaconlib.errors import BeaconLabError, LimitExceeded
from beaconlib.limits import LOCAL_LIMITS, ReadLimits
from beaconlib.survey.dataset import MAX_COORDINATE, RSSI_RANGE, Survey, check_coordinates

# fullmatch: "$" would also match before a final newline in a file name
FINGERPRINT = re.compile(r"(?P<alias>[A-Za-z0-9]+)_(?P<x>-?[0-9.]+)_(?P<y>-?[0-9.]+)_(?P<z>-?[0-9.]+)\.mbd(\.gz)?")


def read_receivers(path: str | Path, limits: ReadLimits = LOCAL_LIMITS
                   ) -> tuple[list[str], dict[str, str], np.ndarray, np.ndarray]:
    """(receiver macs, alias -> mac, xy (R, 2), z (R,)) from ``tetam.dev``: finite positions,
    at most ``survey_transmitters`` receivers."""
    path = Path(path)
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if line.startswith("Dongles:"):
            try:
                dongles = json.loads(line.split(":", 1)[1])
                macs = list(dongles)
                if len(macs) > limits.survey_transmitters:
                    raise LimitExceeded("survey", "survey_transmitters", f"{path} line {number}: more than "
                                                                         f"{limits.survey_transmitters} receivers")
                xyz = np.array([dongles[m][0] for m in macs], dtype=np.float64).reshape(-1, 3)
                aliases = {str(dongles[m][2]): m for m in macs}
            except BeaconLabError:
                raise
            except (ValueError, TypeError, IndexError, KeyError, AttributeError, RecursionError) as exc:
                raise BeaconLabError("survey", f"{path} line {number}: malformed Dongles entry "
                                               f"({str(exc)[:200] or type(exc).__name__})") from None
            if len(macs) != len(xyz) or not np.isfinite(xyz).all():
                raise BeaconLabError(
                    "survey", f"{path} line {number}: a receiver's position is not three finite numbers"
                )
            return macs, aliases, xyz[:, :2], xyz[:, 2]
    raise BeaconLabError("survey", f"{path}: no 'Dongles:' line")


def _lines(path: Path):
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as f:
        for number, line in enumerate(f, start=1):
            if line.strip():
                yield number, line.strip().split(",")


class _Counter:
    """Readings left out (for the message a strict read gives), and every reading read,
    against ``tetam_readings``."""

    def __init__(self, strict: bool, limits: ReadLimits = LOCAL_LIMITS):
        self.strict, self.count, self.limits, self.read = strict, 0, limits, 0

    def one_more(self, path: Path, number: int) -> None:
        self.read += 1
        if self.read > self.limits.tetam_readings:
            raise LimitExceeded("survey", "tetam_readings", f"{path} line {number}: more than "
                                                            f"{self.limits.tetam_readings} readings in the archive")

    def out_of_range(self, path: Path, number: int, text: str) -> None:
        if self.strict:
            raise BeaconLabError("survey", f"{path} line {number}: RSSI {text} outside "
                                 f"[{RSSI_RANGE[0]:g}, {RSSI_RANGE[1]:g}] dBm")
        self.count += 1


def _readings(path: Path, index: dict[str, int], columns: int, counter: _Counter):
    """(line number, fields, timestamp, receiver index, rssi) of every usable line of
    ``path``: malformed lines and unknown receivers refused, out-of-range readings counted."""
    for number, fields in _lines(path):
        counter.one_more(path, number)
        reading = _reading(path, number, fields, columns, counter)
        if reading is None:
            continue
        t, mac, rssi = reading
        if mac not in index:
            raise BeaconLabError("survey", f"{path} line {number}: unknown receiver {mac!r}")
        yield number, fields, t, index[mac], rssi


def _reading(path: Path, number: int, fields: list[str], columns: int,
             counter: _Counter) -> tuple[float, str, float] | None:
    if len(fields) < columns:
        raise BeaconLabError("survey", f"{path} line {number}: {len(fields)} fields, expected {columns}")
    try:
        t, rssi = float(fields[0]), float(fields[3])
    except ValueError:
        raise BeaconLabError("survey", f"{path} line {number}: timestamp or RSSI is not a number") from None
    if not math.isfinite(t):
        raise BeaconLabError("survey", f"{path} line {number}: a non-finite timestamp")
    if not RSSI_RANGE[0] <= rssi <= RSSI_RANGE[1]:
        counter.out_of_range(path, number, fields[3])
        return None
    return t, fields[1], rssi


def _windows(times: np.ndarray, window: float, where: Path, limits: ReadLimits = LOCAL_LIMITS) -> np.ndarray:
    """Each reading's window, as its rank among the windows that have readings (0, 1, ...
    in time order): empty windows are left out anyway, and ranks keep the arrays as long as
    the readings however far apart the timestamps are. A span past ``tetam_span_seconds``
    is refused."""
    span = float(times.max() - times.min())
    if not span <= limits.tetam_span_seconds:
        raise LimitExceeded("survey", "tetam_span_seconds", f"{where}: readings {span:.6g} s apart, more than "
                                                            f"{limits.tetam_span_seconds:g} s")
    slots = np.floor((times - times.min()) / window).astype(np.int64)
    return np.unique(slots, return_inverse=True)[1].reshape(-1)


def _mean_by_window(slots: np.ndarray, receivers: np.ndarray, rssi: np.ndarray, count: int) -> np.ndarray:
    """(windows, receivers) mean RSSI, NaN where a receiver heard nothing in a window."""
    windows = int(slots.max()) + 1
    total, seen = np.zeros((windows, count)), np.zeros((windows, count))
    np.add.at(total, (slots, receivers), rssi)
    np.add.at(seen, (slots, receivers), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(seen > 0, total / seen, np.nan)


def read_fingerprints(folder: str | Path, macs: list[str], aliases: dict[str, str], window: float = 1.0,
                      counter: _Counter | None = None):
    """(xy, z, rssi) of the windows of every surveyed point in ``folder``."""
    folder = Path(folder)
    counter = counter or _Counter(strict=True)
    index = {m: i for i, m in enumerate(macs)}
    # (times, receivers, rssi) per point, as arrays of machine numbers (8 bytes a value, not a tuple's ~100)
    by_point: dict[tuple[float, float, float], tuple[array, array, array]] = defaultdict(
        lambda: (array("d"), array("q"), array("d")))
    files = sorted(p for p in folder.iterdir() if FINGERPRINT.fullmatch(p.name))
    if not files:
        raise BeaconLabError("survey", f"{folder}: no fingerprint files (<receiver>_<x>_<y>_<z>.mbd[.gz])")
    for path in files:
        m = FINGERPRINT.fullmatch(path.name)
        if m["alias"] not in aliases:
            raise BeaconLabError("survey", f"{path}: receiver {m['alias']!r} is not in tetam.dev")
        try:
            point = (float(m["x"]), float(m["y"]), float(m["z"]))
        except ValueError:  # "1.2.3"
            raise BeaconLabError("survey", f"{path}: the file name's position is not three numbers") from None
        times, receivers, values = by_point[point]
        for _, _, t, receiver, rssi in _readings(path, index, 4, counter):
            times.append(t)
            receivers.append(receiver)
            values.append(rssi)
    xy, z, rows = [], [], []
    for point, (times, receivers, values) in sorted(by_point.items()):
        if not times:
            continue
        slots = _windows(np.frombuffer(times), window, folder / f"point {point}", counter.limits)
        samples = _mean_by_window(slots, np.frombuffer(receivers, dtype=np.int64), np.frombuffer(values), len(macs))
        samples = samples[np.isfinite(samples).any(1)]
        rows.append(samples)
        xy.extend([point[:2]] * len(samples))
        z.extend([point[2]] * len(samples))
    if not rows:
        raise BeaconLabError("survey", f"{folder}: no readings in range")
    return np.array(xy).reshape(-1, 2), np.array(z), np.vstack(rows)


def read_track(path: str | Path, macs: list[str], period: float = 1.0, counter: _Counter | None = None):
    """(xy, z, rssi) of a track's windows, at the window's mean ground-truth position."""
    path = Path(path)
    counter = counter or _Counter(strict=True)
    index = {m: i for i, m in enumerate(macs)}
    times, receivers, rssi, positions = array("d"), array("q"), array("d"), array("d")
    for number, fields, t, receiver, value in _readings(path, index, 7, counter):
        try:
            xyz = [float(v) for v in fields[4:7]]
        except ValueError:
            raise BeaconLabError("survey", f"{path} line {number}: the position is not three numbers") from None
        if not all(math.isfinite(v) and abs(v) <= MAX_COORDINATE for v in xyz):
            raise BeaconLabError("survey", f"{path} line {number}: the position must be finite numbers of "
                                           f"magnitude at most {MAX_COORDINATE:g}")
        times.append(t)
        receivers.append(receiver)
        rssi.append(value)
        positions.extend(xyz)
    if not times:
        raise BeaconLabError("survey", f"{path}: no readings")
    slots = _windows(np.frombuffer(times), period, path, counter.limits)
    samples = _mean_by_window(slots, np.frombuffer(receivers, dtype=np.int64), np.frombuffer(rssi), len(macs))
    where, counts = np.zeros((len(samples), 3)), np.zeros(len(samples))
    np.add.at(where, slots, np.frombuffer(positions).reshape(-1, 3))
    np.add.at(counts, slots, 1)
    keep = counts > 0
    where = where[keep] / counts[keep, None]
    return where[:, :2], where[:, 2], samples[keep]


def read_tetam(root: str | Path, sets: tuple[str, ...] = ("set_1", "set_2"), tracks: bool = True,
               window: float = 1.0, period: float = 1.0, strict: bool = False,
               limits: ReadLimits = LOCAL_LIMITS) -> Survey:
    """The tetam layout under ``root`` as one survey: a group per fingerprint set (``set_1``,
    ``set_2``) and per track (its file's stem)."""
    root = Path(root)
    counter = _Counter(strict, limits)
    macs, aliases, rxy, rz = read_receivers(root / "cnf" / "tetam.dev", limits)
    parts = [(name, *read_fingerprints(root / "hst" / name, macs, aliases, window, counter)) for name in sets]
    if tracks:
        parts += [(p.name.split(".")[0], *read_track(p, macs, period, counter))
                  for p in sorted((root / "trk").glob("*.mbd"))]
    points = sum(len(p[1]) for p in parts)
    if points > min(limits.survey_points, limits.survey_cells // max(len(macs), 1)):
        raise LimitExceeded("survey", "survey_points" if points > limits.survey_points else "survey_cells",
                            f"{root}: {points} points of {len(macs)} receivers, more than "
                            f"{limits.survey_points} points or {limits.survey_cells} readings in all")
    xy = np.vstack([p[1] for p in parts])
    z = np.concatenate([p[2] for p in parts])
    rssi = np.vstack([p[3] for p in parts])
    group = np.array([name for name, pxy, *_ in parts for _ in range(len(pxy))], dtype=object)
    return check_coordinates(Survey(macs, rxy, rz, None, xy, z, None, group, rssi, dropped=counter.count))
