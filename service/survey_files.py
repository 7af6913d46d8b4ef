"""From uploaded survey files to the two files a dataset keeps: each upload copied to a
private temporary folder within its size cap (UTF-8 text without NUL bytes for the CSVs; an
archive unpacked safely for tetam), read and validated by ``beaconlib`` (``read_survey``,
``read_tetam``), then written back out as the generic CSV pair (``write_survey``) and kept
in the artifact store. A worker therefore always downloads the same two-file shape,
whatever was uploaded.

Every refusal is an ``Invalid`` whose ``loc`` names the form field (``["body", "points"]``,
``["body", "transmitters"]``, ``["body", "archive"]``) and whose message is the reader's one
line with the temporary folder taken out (``points.csv line 3, column 'x': ...``), or a
``PayloadTooLarge``. Nothing reaches the store before the survey has been read whole."""

from __future__ import annotations

import codecs
import csv
import logging
import os
import re
import shutil
import socket
import stat
import tarfile
import tempfile
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import BinaryIO

from beaconlib import (
    BeaconLabError,
    LimitExceeded,
    ReadLimits,
    Survey,
    read_survey,
    read_tetam,
    write_survey,
)
from service.artifacts import ArtifactStore
from service.errors import Invalid, PayloadTooLarge

# what one upload may make the service read or write is bounded by the settings' limits
# (ReadLimits: survey_bytes for one CSV or archive, archive_bytes unpacked, archive_members;
# the request body's own limit, BEACON_MAX_ARTIFACT_BYTES, comes first)
log = logging.getLogger("beacon.service")
FILES = ("points", "transmitters")  # the stored pair, as <name>.csv
_CHUNK = 1 << 20
_BOM = codecs.BOM_UTF8
# a group named after the uploaded points file (read_survey's default is the file's stem)
_STEM = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")  # fullmatch: "$" matches before a final newline


@dataclass(frozen=True)
class StoredSurvey:
    """The validated survey and its stored files: ``{"points": (sha256, size), ...}``."""

    survey: Survey
    files: dict[str, tuple[str, int]]


def _too_large(field: str, limit: str, message: str) -> PayloadTooLarge:
    return PayloadTooLarge.over(["body", field], f"{field}: {message} (limit {limit})", limit)


def copy_text(source: BinaryIO, dest: Path, field: str, limit: int | None = None) -> None:
    """``source`` to ``dest``: at most ``limit`` bytes, UTF-8 without NUL bytes (a leading
    byte-order mark dropped), else a 413 or a 422 at ``["body", field]``. ``limit``: by
    default ``survey_bytes``'s."""
    limit = ReadLimits().survey_bytes if limit is None else limit
    decoder, size, first = codecs.getincrementaldecoder("utf-8")(), 0, True
    with open(dest, "wb") as out:
        while block := source.read(_CHUNK):
            size += len(block)
            if size > limit:
                raise _too_large(field, "survey_bytes", f"larger than {limit:,} bytes")
            if first and block.startswith(_BOM):
                block = block[len(_BOM):]
            first = False
            try:
                text = decoder.decode(block)
            except UnicodeDecodeError as exc:
                raise Invalid.at(["body", field], f"not UTF-8 text (byte {size - len(block) + exc.start})") from None
            if "\x00" in text:
                raise Invalid.at(["body", field], "text must not contain NUL bytes")
            out.write(block)
    try:
        decoder.decode(b"", final=True)
    except UnicodeDecodeError:
        raise Invalid.at(["body", field], "not UTF-8 text (it ends inside a character)") from None


def _message(exc: Exception, folder: Path) -> str:
    """The reader's line with the temporary folder's path taken out."""
    text = exc.message if isinstance(exc, BeaconLabError) else f"{type(exc).__name__}: {exc}"
    return " ".join(text.replace(f"{folder}/", "").replace(str(folder), "").split())[:1000]


def _refused(exc: Exception, folder: Path, field: str) -> PayloadTooLarge | Invalid:
    """A reader's refusal as the service answers it: a 413 naming the bound for a
    ``LimitExceeded``, else a 422 at ``["body", field]`` with the reader's line."""
    if isinstance(exc, LimitExceeded):
        return PayloadTooLarge.over(["body", field], _message(exc, folder), exc.limit)
    return Invalid.at(["body", field], _message(exc, folder))


# what a reader can raise on a file that is not what it claims (a truncated gzip stream, a
# CSV field past csv's limit, bytes that are no text): the upload's fault, not the service's
UNREADABLE = (OSError, EOFError, UnicodeDecodeError, zlib.error, csv.Error)


def read_csv_pair(points: BinaryIO, transmitters: BinaryIO, *, points_filename: str | None,
                  columns: dict[str, str], ignore: list[str], folder: Path,
                  limits: ReadLimits | None = None) -> Survey:
    """The survey of the uploaded pair (copied into ``folder`` as points.csv and
    transmitters.csv). A points file without a group column has one group, the uploaded
    file's stem (as ``read_survey`` names it after a file on disk)."""
    limits = limits or ReadLimits()
    copy_text(points, folder / "points.csv", "points", limits.survey_bytes)
    copy_text(transmitters, folder / "transmitters.csv", "transmitters", limits.survey_bytes)
    stem = PurePosixPath(points_filename or "").stem
    try:
        return read_survey(folder / "points.csv", folder / "transmitters.csv", columns=columns, ignore=ignore,
                           group=stem if _STEM.fullmatch(stem) else "points", limits=limits)
    except Exception as exc:  # BeaconLabError and UNREADABLE; anything else is the file's fault too
        message = _message(exc, folder)
        field = "transmitters" if message.startswith("transmitters.csv") or (
            isinstance(exc, BeaconLabError) and exc.field.startswith("transmitter")) else "points"
        if not isinstance(exc, (BeaconLabError, *UNREADABLE)):
            log.warning("the survey reader raised %s on an upload", type(exc).__name__)
        raise _refused(exc, folder, field) from None


# an archive that cannot be unpacked (encrypted or unknown-method zip members, a broken tar),
# and what the tetam reader raises on names and files it was not written for (a point named
# "1.2.3", a set whose every reading is out of range)
ARCHIVE_ERRORS = (zipfile.BadZipFile, tarfile.TarError, RuntimeError, NotImplementedError, ValueError, IndexError)


def _member_path(name: str) -> PurePosixPath:
    """An archive member's path, refused if absolute or if it climbs out (``..``)."""
    path = PurePosixPath(name.replace("\\", "/"))
    if not name or path.is_absolute() or re.match(r"[A-Za-z]:", name) or ".." in path.parts:
        raise Invalid.at(["body", "archive"], f"member {name[:200]!r}: absolute paths and '..' are not allowed")
    return path


def _copy_member(source: BinaryIO, dest: Path, budget: list[int], limits: ReadLimits) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    with open(dest, "wb") as out:
        while block := source.read(_CHUNK):
            budget[0] -= len(block)
            if budget[0] < 0:
                raise _too_large("archive", "archive_bytes", f"more than {limits.archive_bytes:,} bytes unpacked")
            out.write(block)


def unpack(archive: Path, dest: Path, limits: ReadLimits | None = None) -> None:
    """A .zip or .tar.gz (or plain .tar) into ``dest``: regular files and folders only (no
    links, devices or fifos), no absolute paths or ``..``, at most ``archive_members`` members
    and ``archive_bytes`` unpacked (counted on the bytes written, not the sizes the archive
    declares). Members are written by this code, never by ``extractall``."""
    limits = limits or ReadLimits()
    budget = [limits.archive_bytes]
    too_many = _too_large("archive", "archive_members", f"more than {limits.archive_members:,} members")
    if zipfile.is_zipfile(archive):
        with zipfile.ZipFile(archive) as zf:
            infos = zf.infolist()
            if len(infos) > limits.archive_members:
                raise too_many
            for info in infos:
                path = _member_path(info.filename)
                kind = stat.S_IFMT(info.external_attr >> 16)
                if kind not in (0, stat.S_IFREG, stat.S_IFDIR):
                    raise Invalid.at(["body", "archive"], f"member {info.filename[:200]!r}: links and special "
                                                          "files are not allowed")
                if info.is_dir():
                    (dest / path).mkdir(parents=True, exist_ok=True)
                    continue
                with zf.open(info) as source:
                    _copy_member(source, dest / path, budget, limits)
        return
    try:
        tar = tarfile.open(archive, mode="r:*")
    except tarfile.TarError:
        raise Invalid.at(["body", "archive"], "not a .zip, .tar.gz or .tar archive") from None
    with tar:
        for count, member in enumerate(tar, start=1):
            if count > limits.archive_members:
                raise too_many
            path = _member_path(member.name)
            if member.isdir():
                (dest / path).mkdir(parents=True, exist_ok=True)
            elif member.isreg():
                _copy_member(tar.extractfile(member), dest / path, budget, limits)
            else:
                raise Invalid.at(["body", "archive"], f"member {member.name[:200]!r}: links and special files "
                                                      "are not allowed")


def tetam_root(folder: Path) -> Path:
    """The folder holding ``cnf/tetam.dev``: the archive's top, or its one top-level folder."""
    if (folder / "cnf" / "tetam.dev").is_file():
        return folder
    tops = [p for p in folder.iterdir() if p.is_dir()]
    if len(tops) == 1 and (tops[0] / "cnf" / "tetam.dev").is_file():
        return tops[0]
    raise Invalid.at(["body", "archive"], "no cnf/tetam.dev at the archive's top or in its one top-level folder")


def read_tetam_archive(archive: BinaryIO, *, folder: Path, limits: ReadLimits | None = None) -> Survey:
    """The survey of an uploaded tetam archive: every fingerprint set under ``hst/`` and
    every track under ``trk/``, at the reader's default 1 s windows, out-of-range readings
    left out and counted."""
    limits = limits or ReadLimits()
    packed = folder / "archive"
    with open(packed, "wb") as out:
        size = 0
        while block := archive.read(_CHUNK):
            size += len(block)
            if size > limits.survey_bytes:
                raise _too_large("archive", "survey_bytes", f"larger than {limits.survey_bytes:,} bytes")
            out.write(block)
    unpacked = folder / "unpacked"
    unpacked.mkdir()
    try:
        unpack(packed, unpacked, limits)
        root = tetam_root(unpacked)
        sets = tuple(sorted(p.name for p in (root / "hst").iterdir() if p.is_dir())) if (root / "hst").is_dir() else ()
        if not sets:
            raise Invalid.at(["body", "archive"], "no fingerprint sets: the archive has no folder under hst/")
        return read_tetam(root, sets=sets, limits=limits)
    except (Invalid, PayloadTooLarge):
        raise
    except Exception as exc:  # BeaconLabError, UNREADABLE, ARCHIVE_ERRORS; anything else is the archive's fault too
        if not isinstance(exc, (BeaconLabError, *UNREADABLE, *ARCHIVE_ERRORS)):
            log.warning("the tetam reader raised %s on an upload", type(exc).__name__)
        raise _refused(exc, unpacked, "archive") from None


def store_survey(survey: Survey, store: ArtifactStore, folder: Path, field: str) -> StoredSurvey:
    """``survey`` written as the generic CSV pair and kept in ``store``."""
    out = folder / "normalised"
    out.mkdir()
    try:
        write_survey(survey, out / "points.csv", out / "transmitters.csv")
    except BeaconLabError as exc:
        raise Invalid.at(["body", field], exc.message) from None
    return StoredSurvey(survey, {name: store.save_bytes((out / f"{name}.csv").read_bytes()) for name in FILES})


def scratch_folder(root: Path | None = None) -> tempfile.TemporaryDirectory:
    """A private temporary folder (under ``root``, the process's scratch folder), removed
    with everything in it when the request is done."""
    return tempfile.TemporaryDirectory(prefix="beacon-dataset-", dir=root)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process
    return True


def prepare_scratch(base: Path) -> Path:
    """A new scratch folder for this app, ``base/<host>-<pid>-<random>``; the folders there
    of this host's processes that are gone (a service killed mid-upload leaves its files)
    are removed. Other hosts' folders (a shared artifact directory) are left alone, and so
    are those of live processes (other server processes, other apps of this one)."""
    host = socket.gethostname()
    base.mkdir(parents=True, exist_ok=True)
    for folder in base.iterdir():
        parts = folder.name.rsplit("-", 2)
        if len(parts) == 3 and parts[0] == host and parts[1].isdigit() and not _alive(int(parts[1])):
            shutil.rmtree(folder, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f"{host}-{os.getpid()}-", dir=base))


def remove_scratch(folder: Path) -> None:
    """The process's scratch folder and whatever uploads in flight left there (shutdown)."""
    shutil.rmtree(folder, ignore_errors=True)

