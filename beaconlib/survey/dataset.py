"""A survey: transmitters (access points or beacons) at known positions, and points where
the RSS from each was measured (or not heard).

``rssi`` is a (points x transmitters) float array in dBm with NaN for "not heard"; ``group``
names what splits use (a survey set, a track, a day). The reciprocal case (one moving
emitter, fixed receivers) is the same structure with the receivers as "transmitters"."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from beaconlib.errors import BeaconLabError

RSSI_RANGE = (-130.0, 0.0)  # dBm a reading may have
# a coordinate's magnitude (map units; UJIIndoorLoc's northings are ~4.9e6 m): within it any
# mean, sum or square of a survey's coordinates is a finite float
MAX_COORDINATE = 1e9


def check_coordinates(survey: Survey) -> Survey:
    """``survey``, if every position it holds (transmitters' and points') is a finite number
    of magnitude at most ``MAX_COORDINATE``; else a ``BeaconLabError`` naming the first one.
    The readers' last check: what a reader accepts can be stored, written and read back
    (``Survey.unplaced`` alone makes positions NaN, on purpose)."""
    for name in ("transmitter_xy", "transmitter_z", "transmitter_floor", "xy", "z", "floor"):
        values = getattr(survey, name)
        if values is None:
            continue
        values = np.asarray(values, dtype=np.float64)
        bad = ~(np.isfinite(values) & (np.abs(values) <= MAX_COORDINATE))
        if bad.any():
            at = int(np.argwhere(bad)[0][0])
            raise BeaconLabError(
                f"{name}.{at}",
                f"coordinates must be finite numbers of magnitude at most "
                f"{MAX_COORDINATE:g}, got {values.reshape(len(values), -1)[at].tolist()}",
            )
    return survey


def _pick(values: np.ndarray | None, mask: np.ndarray) -> np.ndarray | None:
    return None if values is None else values[mask]


@dataclass(frozen=True, eq=False)
class Survey:
    transmitters: list[str]  # ids, in the column order of ``rssi``
    transmitter_xy: np.ndarray  # (T, 2)
    transmitter_z: np.ndarray | None  # (T,) or None
    transmitter_floor: np.ndarray | None  # (T,) or None
    xy: np.ndarray  # (N, 2) measurement points
    z: np.ndarray | None
    floor: np.ndarray | None
    group: np.ndarray  # (N,) strings
    rssi: np.ndarray  # (N, T) dBm, NaN = not heard
    dropped: int = 0  # readings a lenient reader left out (e.g. RSSI outside the range)

    def __post_init__(self):
        t, n = len(self.transmitters), len(self.xy)
        if len(set(self.transmitters)) != t:
            raise BeaconLabError("transmitters", "transmitter ids must be unique")
        if self.transmitter_xy.shape != (t, 2) or self.rssi.shape != (n, t) or self.group.shape != (n,):
            raise BeaconLabError("survey", "inconsistent shapes")
        heard = self.rssi[np.isfinite(self.rssi)]
        if heard.size and (heard.min() < RSSI_RANGE[0] or heard.max() > RSSI_RANGE[1]):
            raise BeaconLabError("rssi", f"readings must lie in [{RSSI_RANGE[0]:g}, {RSSI_RANGE[1]:g}] dBm")

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def groups(self) -> list[str]:
        return sorted(set(self.group.tolist()))

    def subset(self, mask: np.ndarray) -> Survey:
        """The points where ``mask`` holds (all transmitters kept)."""
        return Survey(self.transmitters, self.transmitter_xy, self.transmitter_z, self.transmitter_floor,
                      self.xy[mask], _pick(self.z, mask), _pick(self.floor, mask), self.group[mask],
                      self.rssi[mask], self.dropped)

    def unplaced(self) -> Survey:
        """The same readings with the positions, heights and floors unknown (NaN, None): what
        a method is given of the test points, whose positions are read only to score."""
        return Survey(self.transmitters, self.transmitter_xy, self.transmitter_z, self.transmitter_floor,
                      np.full_like(self.xy, np.nan, dtype=np.float64), None, None, self.group, self.rssi, self.dropped)

    def split(self, train: list[str], test: list[str]) -> tuple[Survey, Survey]:
        """(train, test) by group; a group named in neither is left out, one in both refused."""
        unknown = (set(train) | set(test)) - set(self.groups)
        if unknown:
            raise BeaconLabError("split", f"unknown group(s) {sorted(unknown)}; the survey has {self.groups}")
        if set(train) & set(test):
            raise BeaconLabError("split", f"group(s) {sorted(set(train) & set(test))} in both train and test")
        return self.subset(np.isin(self.group, train)), self.subset(np.isin(self.group, test))

    def summary(self) -> dict:
        heard = np.isfinite(self.rssi)
        return {"transmitters": len(self.transmitters), "points": len(self), "groups": self.groups,
                "heard_fraction": float(heard.mean()) if heard.size else 0.0, "dropped_readings": self.dropped,
                "extent": [float(v) for v in (*self.xy.min(0), *self.xy.max(0))] if len(self) else None}
