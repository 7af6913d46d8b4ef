"""Text from callers, made safe to show: control characters written as visible escapes.

A worker id, an error line, a group name from an uploaded file or a request path may hold
ESC, BEL, backspace, a carriage return, DEL, C1 controls or bidirectional overrides; written
raw to a terminal (a log tailed, a JSON field printed by a client) they rewrite what the
reader sees. ``shown`` turns each into ``\\xNN`` / ``\\uNNNN`` text; tabs and newlines stay
(log lines quote them; one-line fields refuse them). The service's log lines and every JSON
response go through it (``service.logs``, ``ShownJSONResponse``)."""

from __future__ import annotations

import re

from fastapi.responses import JSONResponse

# C0 but tab and newline, DEL, C1, and the bidirectional embeddings, overrides and isolates
_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def _escape(match: re.Match) -> str:
    code = ord(match.group())
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def shown(text: str) -> str:
    """``text`` with each control character as a visible escape (see the module)."""
    return _CONTROL.sub(_escape, text)


def shown_value(value):
    """``value`` (JSON-like) with every string, keys included, ``shown``. Iterative: a deep
    value cannot exhaust the stack."""
    if isinstance(value, str):
        return shown(value)
    if not isinstance(value, (dict, list, tuple)):
        return value
    root: list = [value]
    stack = [(root, 0)]
    while stack:
        parent, key = stack.pop()
        node = parent[key]
        if isinstance(node, str):
            parent[key] = shown(node)
        elif isinstance(node, dict):
            copy = {shown(k) if isinstance(k, str) else k: v for k, v in node.items()}
            parent[key] = copy
            stack.extend((copy, k) for k in copy)
        elif isinstance(node, (list, tuple)):
            copy = list(node)
            parent[key] = copy
            stack.extend((copy, i) for i in range(len(copy)))
    return root[0]


# what a rendered body holds when a string had a control character: JSON's own escape of
# C0 (\u00XX), or the raw UTF-8 of DEL, C1 and the bidirectional marks
_RENDERED = re.compile(rb"\\u00|\x7f|\xc2[\x80-\x9f]|\xe2\x80[\xaa-\xae]|\xe2\x81[\xa6-\xa9]")


class ShownJSONResponse(JSONResponse):
    """A JSON response whose strings are ``shown``: what a reader is served carries no
    control character (a body without one is rendered once, as JSONResponse would)."""

    def render(self, content) -> bytes:
        body = super().render(content)
        return super().render(shown_value(content)) if _RENDERED.search(body) else body


ERROR_LINE_CHARS = 1000  # what readers see of a run's error (the API and the pages)
LOG_LINE_CHARS = 200  # what an event line carries of one


def first_line(text: str | None, limit: int = ERROR_LINE_CHARS) -> str | None:
    """What readers see of an error: its first line, at most ``limit`` characters
    (tracebacks are the admin-only ``traceback.txt``; rows stored before errors were one
    line may hold one)."""
    return None if text is None else text.strip().split("\n", 1)[0][:limit]
