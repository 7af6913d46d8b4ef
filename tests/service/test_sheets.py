"""service.sheets on both databases: a picture's options normalised (so that options drawing
the same picture share its cache entry) and a run's stored result.json read back (None
without one, a RenderError for a file that is no JSON object or cannot be read)."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from beaconlib import protocol
from service import queries, submission
from service.artifacts import ArtifactStore
from service.render import RenderError
from service.sheets import MAX_RESULT_BYTES, picture_options, result_document, result_section


@pytest.mark.parametrize("scale, expected", [
    (123456.0, 123000.0),
    (1.23456, 1.23),
    (0.0012345, 0.00123),
    (9.9999, 10.0),
    (2.0, 2.0),
    (7, 7.0),
    (None, None),
])
def test_the_scale_is_kept_to_three_significant_digits(scale, expected):
    assert picture_options(scale, None) == (expected, None)


def test_options_drawing_the_same_picture_are_equal():
    assert picture_options(0.51234, "a") == picture_options(0.5118, "a") == (0.512, "a")
    assert picture_options(0.512, "a") != picture_options(0.513, "a")


@pytest.mark.parametrize("title, expected", [
    ("Floor 2", "Floor 2"),
    ("  Floor \t 2\n east  ", "Floor 2 east"),
    ("a\u00a0b", "a b"),  # a no-break space is white space too
    ("", None),
    ("   \n\t ", None),
    (None, None),
])
def test_the_titles_white_space_is_collapsed_and_a_blank_one_is_none(title, expected):
    assert picture_options(1.0, title) == (1.0, expected)


@pytest.fixture
def store(tmp_path):
    return ArtifactStore(tmp_path / "artifacts")


@pytest.fixture
def run_id(db):
    with db.session() as session:
        made, _ = submission.submit_experiment(session, body={"spec": {"preset": "smoke"}}, idempotency_key=None,
                                               max_attempts=3)
        return made.runs[0].id


def stored(db, store, run_id: int, data: bytes, size: int | None = None) -> str:
    """``data`` kept in the store as the run's result.json (its row's size ``size`` if given)."""
    sha, length = store.save_bytes(data)
    with db.session() as session:
        queries.artifacts.put(session, run_id=run_id, name=protocol.RESULT_FILE, sha256=sha,
                              size=length if size is None else size, content_type="application/json",
                              job=SimpleNamespace(attempts=1, lease_token_sha256=None))
    return sha


def read(db, store, run_id):
    with db.session() as session:
        return result_document(session, store, run_id)


def test_a_run_without_a_result_has_no_document(db, store, run_id):
    assert read(db, store, run_id) is None
    with db.session() as session:
        assert result_section(session, store, run_id, "design") is None


def test_a_stored_result_is_read_back_with_its_sections(db, store, run_id):
    doc = {"kind": "localization", "design": {"k": 3}, "failures": [1, 2]}
    stored(db, store, run_id, json.dumps(doc).encode())
    assert read(db, store, run_id) == doc
    with db.session() as session:
        assert result_section(session, store, run_id, "design") == {"k": 3}
        assert result_section(session, store, run_id, "failures") is None  # a section is an object
        assert result_section(session, store, run_id, "missing") is None


def test_a_result_that_is_no_json_object_is_a_render_error(db, store, run_id):
    for data in (b"not json", b'{"truncated": ', b"\xff\xfe", b""):
        stored(db, store, run_id, data)  # each put replaces the run's result.json
        with pytest.raises(RenderError, match="cannot be read"):
            read(db, store, run_id)
    for data in (b"[1, 2]", b'"text"', b"3", b"null"):
        stored(db, store, run_id, data)
        with pytest.raises(RenderError, match="not a JSON object"):
            read(db, store, run_id)


def test_a_result_whose_file_is_gone_is_a_render_error(db, store, run_id):
    sha = stored(db, store, run_id, b"{}")
    store.path(sha).unlink()
    with pytest.raises(RenderError, match="cannot be read"):
        read(db, store, run_id)


def test_a_result_past_the_size_read_is_not_parsed(db, store, run_id):
    stored(db, store, run_id, b"not json", size=MAX_RESULT_BYTES + 1)  # the row's size decides, not the bytes
    assert read(db, store, run_id) is None
