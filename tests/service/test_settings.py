"""The service's settings (``service.settings``) from the environment: tokens kept as digests
only (a key given as its digest stays it), a scope no token may hold refused naming the ones
it may, nested limits through ``BEACON_LIMITS__*``, bounds on the numbers."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from service.settings import Scope, Settings, token_digest


def test_tokens_are_kept_as_digests_only(monkeypatch):
    digest = token_digest("w0rker")
    monkeypatch.setenv("BEACON_TOKENS", json.dumps({"s3cret": ["submit"], f"sha256:{digest}": ["worker"]}))
    settings = Settings()
    assert settings.token_hashes() == {token_digest("s3cret"): frozenset({Scope.SUBMIT}),
                                       digest: frozenset({Scope.WORKER})}
    assert "s3cret" not in repr(settings.model_dump())


@pytest.mark.parametrize("scopes", [["read"], ["root"], ["submit", "superuser"]])
def test_a_scope_no_token_may_hold_is_refused(monkeypatch, scopes):
    monkeypatch.setenv("BEACON_TOKENS", json.dumps({"t": scopes}))
    with pytest.raises(ValidationError) as caught:
        Settings()
    message = str(caught.value)
    assert "unknown scope" in message and "submit, worker, admin" in message


def test_a_digest_that_is_not_one_is_hashed_like_any_token():
    odd = "sha256:" + "0" * 63  # one digit short: a token that only looks like a digest
    assert Settings(tokens={odd: ["admin"]}).token_hashes() == {token_digest(odd): frozenset({Scope.ADMIN})}


def test_nested_limits_and_bounds_come_from_the_environment(monkeypatch):
    monkeypatch.setenv("BEACON_LIMITS__WALLS", "1234")
    monkeypatch.setenv("BEACON_MAX_CONCURRENT_UPLOADS", "3")
    settings = Settings()
    assert settings.limits.walls == 1234 and settings.max_concurrent_uploads == 3
    monkeypatch.setenv("BEACON_MAX_CONCURRENT_UPLOADS", "0")
    with pytest.raises(ValidationError, match="max_concurrent_uploads"):
        Settings()
