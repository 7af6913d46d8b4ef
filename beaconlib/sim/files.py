"""Floor-plan input files read with a size cap: every reader (SVG, DXF, PNG, occupancy grid)
refuses a missing, oversized or unreadable file the same way, one line naming its field."""

from __future__ import annotations

from pathlib import Path

from beaconlib.errors import BeaconLabError


def read_capped(source: str | Path, field: str, limit: int, *, text: bool = False,
                neither: str | None = None) -> tuple[str | bytes, str]:
    """(contents, file stem) of the file at ``source``, as text or bytes. A ``BeaconLabError``
    at ``field`` when it is no file (``"... is neither <neither> nor a file"`` when the
    reader also takes the contents themselves), larger than ``limit`` bytes, or unreadable."""
    path = Path(source)
    if not path.is_file():
        what = f"is neither {neither} nor a file" if neither else "is not a file"
        raise BeaconLabError(field, f"{str(source)[:200]!r} {what}")
    if path.stat().st_size > limit:
        raise BeaconLabError(field, f"{path}: larger than {limit} bytes")
    try:
        return (path.read_text() if text else path.read_bytes()), path.stem
    except (OSError, UnicodeDecodeError) as exc:
        raise BeaconLabError(field, f"{path}: cannot be read ({type(exc).__name__})") from None
