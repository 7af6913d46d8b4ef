"""What every request passes before a router sees it: body deadlines, text without NUL
bytes, strict JSON (no NaN or Infinity, bounded nesting), and validation errors that always
render. Hostile input gets a 4xx naming the field, never a 500 or a hang."""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import Callable
from urllib.parse import parse_qsl

from fastapi import HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute

from service.errors import entry
from service.text import ShownJSONResponse

MAX_JSON_DEPTH = 64


class BodyDeadline:
    """Plain ASGI: a request body that sends nothing for ``idle`` seconds, or (outside artifact
    uploads, which may be large) does not arrive whole within ``deadline`` seconds, is cut with
    a 408. Without it a client that stalls mid-body holds a connection and a task forever."""

    def __init__(self, app, idle: float, deadline: float):
        self.app, self.idle, self.deadline = app, idle, deadline

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        loop = asyncio.get_running_loop()
        streaming = "/artifacts/" in scope["path"]
        ends = loop.time() + self.deadline
        done = False

        async def timed_receive():
            nonlocal done
            if done:  # the body is in; later receives wait for a disconnect, untimed
                return await receive()
            wait = self.idle if streaming else max(min(self.idle, ends - loop.time()), 0.0)
            try:
                message = await asyncio.wait_for(receive(), wait)
            except TimeoutError:
                raise HTTPException(408, "request body timed out", headers={"Connection": "close"}) from None
            if message["type"] != "http.request" or not message.get("more_body", False):
                done = True
            return message

        return await self.app(scope, timed_receive, send)


class RejectNul:
    """Plain ASGI: a NUL byte in the path or a query value is a 422 naming it (PostgreSQL text
    cannot hold one; it would otherwise surface as a database error)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http":
            loc = None
            if "\x00" in scope["path"]:
                loc = ["path"]
            else:
                query = scope.get("query_string", b"").decode("latin-1")
                if "%00" in query or "\x00" in query:
                    bad = next((k for k, v in parse_qsl(query, keep_blank_values=True) if "\x00" in k + v), "query")
                    loc = ["query", bad]
            if loc is not None:
                response = JSONResponse({"detail": [entry(loc, "text must not contain NUL bytes")]}, 422)
                return await response(scope, receive, send)
        return await self.app(scope, receive, send)


def json_problem(value) -> tuple[list, str] | None:
    """(path, reason) of the first thing in a parsed JSON document that no column or model can
    hold faithfully — a non-finite number, a NUL in a string or key, nesting past
    ``MAX_JSON_DEPTH`` — or None. Iterative: a deep document cannot exhaust the stack."""
    stack = [(value, [], 0)]
    while stack:
        node, path, depth = stack.pop()
        if depth > MAX_JSON_DEPTH:
            return path, f"nested deeper than {MAX_JSON_DEPTH} levels"
        if isinstance(node, float):
            if not math.isfinite(node):
                return path, "NaN and Infinity are not numbers JSON can carry; send a finite number"
        elif isinstance(node, str):
            if (reason := text_problem(node)) is not None:
                return path, reason
        elif isinstance(node, dict):
            for key, child in node.items():
                if (reason := text_problem(key)) is not None:
                    return [*path, renderable(key)], "keys: " + reason
                stack.append((child, [*path, key], depth + 1))
        elif isinstance(node, list):
            stack.extend((child, [*path, i], depth + 1) for i, child in enumerate(node))
    return None


def text_problem(text: str) -> str | None:
    """Why a string cannot be stored as the same text: a NUL byte (PostgreSQL refuses it) or
    a lone surrogate from a ``\\ud800`` escape (not Unicode: it cannot be encoded, and would
    come back as other characters)."""
    if "\x00" in text:
        return "text must not contain NUL bytes"
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return "text must be valid Unicode (a lone surrogate escape is not)"
    return None


def parse_strict_json(body: bytes):
    """A JSON body: UTF-8 (RFC 8259; ``json.loads`` would also take UTF-16 and UTF-32 bytes,
    which no client of this API sends and a proxy or a log would read as other text), finite
    numbers, text a column can hold, bounded nesting."""
    try:
        text = body.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as exc:
        raise HTTPException(422, [entry(["body"], f"a JSON body must be UTF-8 text (byte {exc.start} is not)")]) \
            from None
    if "\x00" in text:  # no JSON text holds a raw NUL: UTF-16 or UTF-32 without a byte-order mark
        raise HTTPException(422, [entry(["body"], "a JSON body must be UTF-8 text (it has NUL bytes)")])
    try:
        value = json.loads(text)
    except RecursionError:
        raise HTTPException(422, [entry(["body"], f"nested deeper than {MAX_JSON_DEPTH} levels")]) from None
    problem = json_problem(value)
    if problem is not None:
        path, reason = problem
        raise HTTPException(422, [entry(["body", *path], reason)])
    return value


class StrictRequest(Request):
    async def json(self):
        if not hasattr(self, "_json"):
            self._json = parse_strict_json(await self.body())
        return self._json


class StrictRoute(APIRoute):
    """Routes whose JSON bodies go through ``parse_strict_json`` (FastAPI's own parse accepts
    NaN, Infinity and 1e400, which would then become null or fail to render)."""

    def get_route_handler(self) -> Callable:
        handler = super().get_route_handler()

        async def strict_handler(request: Request):
            return await handler(StrictRequest(request.scope, request.receive))

        return strict_handler


def renderable(value):
    """A validation error's echo of the input, made JSON: non-finite numbers as strings."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, str):
        return value.encode("utf-8", "backslashreplace").decode("utf-8")  # lone surrogates as escapes
    if isinstance(value, dict):
        return {renderable(str(k)): renderable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [renderable(v) for v in value]
    if value is None or isinstance(value, (int, float, bool)):
        return value
    return renderable(str(value))


def _echo(value):
    """Scalars are echoed (long text cut to 200 characters); containers are not: a 422 should
    not hand a 10 MB body back."""
    if isinstance(value, str):
        return renderable(value[:200])
    if isinstance(value, (dict, list, tuple)):
        return None
    return renderable(value)


async def validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = []
    for err in exc.errors():
        out = {"loc": renderable(err.get("loc", [])), "msg": renderable(str(err.get("msg", ""))),
               "type": renderable(str(err.get("type", "")))}
        if "input" in err and (echo := _echo(err["input"])) is not None:
            out["input"] = echo
        if "ctx" in err:
            out["ctx"] = renderable(err["ctx"])
        errors.append(out)
    return ShownJSONResponse({"detail": errors}, 422)
