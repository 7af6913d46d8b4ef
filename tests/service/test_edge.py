"""What every request passes before a router sees it (``service.edge``), on the functions
themselves: a JSON document's first unstorable part found with its path (iteratively, however
deep), bodies that are not UTF-8 refused at ``body``, and a validation error's echo always
renderable. The same rules over HTTP: tests/security/test_json_bodies.py, test_bodies.py."""

from __future__ import annotations

import json

import pytest
from fastapi import HTTPException

from service.edge import MAX_JSON_DEPTH, _echo, json_problem, parse_strict_json, renderable, text_problem


def test_the_first_unstorable_value_is_found_with_its_path():
    assert json_problem({"a": [1, 2.5, "x"], "b": {"c": None}}) is None
    path, reason = json_problem({"spec": {"seeds": [0, float("nan")]}})
    assert path == ["spec", "seeds", 1] and "NaN" in reason
    path, reason = json_problem({"name": "a\x00b"})
    assert path == ["name"] and "NUL" in reason
    path, reason = json_problem({"ok": 1, "bad\x00key": 2})
    assert path == ["bad\x00key"] and reason.startswith("keys: ")


def test_nesting_is_bounded_without_recursion():
    deep: list = []
    node = deep
    for _ in range(MAX_JSON_DEPTH + 5):
        node.append([])
        node = node[0]
    path, reason = json_problem(deep)
    assert len(path) == MAX_JSON_DEPTH + 1 and "nested deeper" in reason
    very_deep: list = []
    node = very_deep
    for _ in range(100_000):  # a recursive walk would exhaust the stack here
        node.append([])
        node = node[0]
    assert json_problem(very_deep) is not None


def test_text_a_column_cannot_hold():
    assert text_problem("plain ✓ text") is None
    assert "NUL" in text_problem("a\x00")
    assert "surrogate" in text_problem("\ud800")


@pytest.mark.parametrize("body, where", [
    ("{\"a\": 1}".encode("utf-16"), "byte 0"),  # UTF-16 with its mark: not UTF-8 (byte 0 is 0xff)
    ("{\"a\": 1}".encode("utf-16-le"), "NUL"),  # without the mark it decodes as UTF-8, NULs between
    (b"{\"a\": \"\xff\"}", "byte 7"),
    (b"{\"a\": NaN}", "NaN"),
    (b"{\"a\": 1e400}", "NaN and Infinity"),  # parsed as inf
    (b"{\"a\": \"\\u0000\"}", "NUL"),
    (b"{\"a\": \"\\ud800\"}", "surrogate"),
])
def test_a_body_that_cannot_be_stored_is_a_422_at_body(body, where):
    with pytest.raises(HTTPException) as caught:
        parse_strict_json(body)
    assert caught.value.status_code == 422
    (error,) = caught.value.detail
    assert error["loc"][0] == "body" and where in error["msg"]


def test_a_utf8_body_with_a_byte_order_mark_parses():
    assert parse_strict_json("\ufeff{\"name\": \"é\"}".encode()) == {"name": "é"}


def test_an_echo_always_renders_as_json():
    value = {"x": float("inf"), "s": "\ud800", 3: [float("-inf"), None, True, object()]}
    shown = renderable(value)
    json.dumps(shown, allow_nan=False)  # raises if anything is left unrenderable
    assert shown["x"] == "inf" and shown["s"] == "\\ud800" and shown["3"][0] == "-inf"
    assert _echo("x" * 1000) == "x" * 200 and _echo({"big": "body"}) is None and _echo(2.5) == 2.5
