"""Upload handling below the API: text checks, safe unpacking, the normalised pair."""

from __future__ import annotations

import codecs
import io
import tarfile
import zipfile

import pytest

from beaconlib import ReadLimits
from service import survey_files
from service.errors import Invalid, PayloadTooLarge


def test_text_is_copied_without_its_byte_order_mark(tmp_path):
    survey_files.copy_text(io.BytesIO(codecs.BOM_UTF8 + "x,y,größe\n".encode()), tmp_path / "p.csv", "points")
    assert (tmp_path / "p.csv").read_text() == "x,y,größe\n"


def test_a_character_cut_at_the_end_is_not_text(tmp_path):
    with pytest.raises(Invalid, match="ends inside a character"):
        survey_files.copy_text(io.BytesIO("x,ö".encode()[:-1]), tmp_path / "p.csv", "points")


def _tar(tmp_path, *names: str) -> str:
    path = tmp_path / "a.tar.gz"
    with tarfile.open(path, "w:gz") as tar:
        for name in names:
            info = tarfile.TarInfo(name)
            info.size = 2
            tar.addfile(info, io.BytesIO(b"ok"))
    return path


@pytest.mark.parametrize("name", ["../evil", "a/../../evil", "/evil", "C:/evil", "..\\evil"])
def test_a_climbing_member_is_refused_before_anything_is_written(tmp_path, name):
    dest = tmp_path / "dest"
    dest.mkdir()
    with pytest.raises(Invalid, match="not allowed"):
        survey_files.unpack(_tar(tmp_path, "fine.txt", name), dest)
    assert not (tmp_path / "evil").exists() and not list(tmp_path.glob("**/evil"))


def test_unpacked_bytes_are_counted_as_written(tmp_path):
    path = tmp_path / "a.zip"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("big.txt", b"0" * 100_000)  # compresses to a few hundred bytes
    with pytest.raises(PayloadTooLarge, match="unpacked") as caught:
        survey_files.unpack(path, tmp_path, ReadLimits(archive_bytes=50_000))
    assert caught.value.detail[0]["ctx"] == {"limit": "archive_bytes"}
    with pytest.raises(PayloadTooLarge, match="members") as caught:
        survey_files.unpack(_tar(tmp_path, "a", "b"), tmp_path / "d", ReadLimits(archive_members=1))
    assert caught.value.detail[0]["ctx"] == {"limit": "archive_members"}
