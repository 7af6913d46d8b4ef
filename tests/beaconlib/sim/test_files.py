"""The capped file read every floor-plan reader shares: missing, oversized and unreadable
files are one line naming the reader's field."""

from __future__ import annotations

import pytest

from beaconlib.errors import BeaconLabError
from beaconlib.sim.files import read_capped


def test_contents_and_stem(tmp_path):
    (tmp_path / "plan.svg").write_text("<svg/>")
    assert read_capped(tmp_path / "plan.svg", "svg", 100, text=True) == ("<svg/>", "plan")
    assert read_capped(tmp_path / "plan.svg", "svg", 100) == (b"<svg/>", "plan")


def test_refusals_name_the_field(tmp_path):
    with pytest.raises(BeaconLabError, match=r"^png: 'nowhere' is neither PNG bytes nor a file$"):
        read_capped("nowhere", "png", 10, neither="PNG bytes")
    with pytest.raises(BeaconLabError, match=r"^occ: 'nowhere' is not a file$"):
        read_capped("nowhere", "occ", 10)
    (tmp_path / "big.occ").write_text("x" * 11)
    with pytest.raises(BeaconLabError, match=r"^occ: .*big\.occ: larger than 10 bytes$"):
        read_capped(tmp_path / "big.occ", "occ", 10)
    (tmp_path / "bad.svg").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(BeaconLabError, match=r"cannot be read \(UnicodeDecodeError\)"):
        read_capped(tmp_path / "bad.svg", "svg", 100, text=True)
