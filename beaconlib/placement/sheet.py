"""The install sheet: a placement as the list a person mounts beacons from.

One row a beacon, numbered from 1 in the placement's order (locked beacons first, as the
engine keeps them), with its position in the plan's units, its channel (as the spec counts
them, from 0) and, for an engine's placement, whether it was already mounted and what it
gains (the objective without it, less with it: how much worse the layout gets if it is left
out). Pure standard library: the service and the CLI write it without numpy or torch."""

from __future__ import annotations

import csv
import io

COLUMNS = ("number", "x", "y", "channel", "status", "gain")


def sheet_rows(placement: dict, design: dict | None = None) -> list[dict]:
    """The rows of ``placement`` (a result's ``placement`` section) with ``design`` (its
    ``design`` section, or None)."""
    beacons = placement.get("beacons") or []
    locked = int(design.get("locked", 0)) if design else 0
    gains = list(design.get("gains") or []) if design else []
    rows = []
    for i, b in enumerate(beacons):
        added = i - locked
        status = "mounted" if i < locked else "new" if design else ""
        gain = gains[added] if design and 0 <= added < len(gains) and gains[added] is not None else None
        rows.append({"number": i + 1, "x": float(b["x"]), "y": float(b["y"]), "channel": int(b["channel"]),
                     "status": status, "gain": gain})
    return rows


def sheet_csv(placement: dict, design: dict | None = None, units: str = "map units") -> str:
    """The install sheet as CSV text: a comment line naming the units, then a header and one
    row a beacon (coordinates to 4 decimals, gains to 6 significant digits)."""
    out = io.StringIO()
    out.write(f"# beacon install sheet; x and y in {units} from the plan origin (0, 0); channel from 0\n")
    writer = csv.DictWriter(out, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in sheet_rows(placement, design):
        writer.writerow({**row, "x": f"{row['x']:.4f}", "y": f"{row['y']:.4f}",
                         "gain": "" if row["gain"] is None else f"{row['gain']:.6g}"})
    return out.getvalue()
