"""One settings object, read from ``BEACON_*`` environment variables."""

from __future__ import annotations

import hashlib
import re
from enum import StrEnum
from functools import lru_cache
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from beaconlib import ReadLimits


class Scope(StrEnum):
    """What a caller may do. A token is given some of ``TOKEN_SCOPES``: ``submit`` (maps,
    experiments, reads), ``worker`` (the worker protocol only), ``admin`` (everything).
    ``read`` is what a route needs to be read: no token is given it, every submit token has
    it, and so does a caller without a token when anonymous reads are on (``service.auth``)."""

    READ = "read"
    SUBMIT = "submit"
    WORKER = "worker"
    ADMIN = "admin"


TOKEN_SCOPES = (Scope.SUBMIT, Scope.WORKER, Scope.ADMIN)
DIGEST = re.compile(r"sha256:[0-9a-f]{64}")  # fullmatch: "$" matches before a final newline


def token_digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="BEACON_", extra="ignore", env_nested_delimiter="__")

    database_url: str = "sqlite:///./beacon-lab.db"
    artifact_dir: Path = Path("./artifacts")
    host: str = "127.0.0.1"
    port: int = 8000
    workers: int = Field(1, ge=1, le=64)  # uvicorn server processes sharing the port
    # token -> scopes, e.g. BEACON_TOKENS='{"s3cret": ["submit"], "w0rker": ["worker"]}'; a key
    # may be given as its digest, "sha256:<hex>", so the plaintext need not be configured at all.
    # Once read, only digests are kept (the validator below): nothing in the process holds a token.
    tokens: dict[str, frozenset[Scope]] = Field(default_factory=dict)
    anonymous_read: bool = False
    # the pages' sign-in sessions (service.pages.session): one ends this long after sign-in,
    # or after this long without a request, whichever comes first
    session_hours: float = Field(12.0, gt=0, le=24 * 90)
    session_idle_minutes: float = Field(60.0, gt=0, le=24 * 60 * 90)
    # anonymous readers (where anonymous_read is on), per client address (service.ratelimit):
    # a bucket of this many requests, refilled at this rate; a picture or a recording costs
    # rate_limit_drawn_cost of it; 0 turns the limit off
    anonymous_burst: int = Field(120, ge=0, le=1_000_000)
    anonymous_per_second: float = Field(2.0, ge=0, le=1_000_000)
    anonymous_drawn_cost: int = Field(10, ge=1, le=1000)
    lease_seconds: float = Field(60.0, gt=0)
    max_attempts: int = Field(3, ge=1)
    max_body_bytes: int = Field(10 * 1024 * 1024, ge=1)
    max_artifact_bytes: int = Field(1024 * 1024 * 1024, ge=1)
    max_heartbeat_points: int = Field(10_000, ge=1)
    # a request body that sends nothing for this long is cut (408); a whole non-artifact body
    # must arrive within the deadline
    body_idle_seconds: float = Field(30.0, gt=0)
    body_deadline_seconds: float = Field(120.0, gt=0)
    # a connection whose request line and headers have not all arrived this long after it
    # opened (or after its last response) is closed (service.serving); an idle keep-alive
    # connection is closed after keep_alive_seconds (uvicorn's timeout_keep_alive)
    header_timeout_seconds: float = Field(10.0, gt=0)
    keep_alive_seconds: int = Field(5, ge=1)
    # with workers > 1: how long a server process may take to answer its supervisor's health
    # check (uvicorn's default, 5 s, kills processes still importing the app on a loaded host)
    worker_start_seconds: int = Field(120, ge=1)
    expiry_check_seconds: float = Field(2.0, gt=0)
    # SQLite keeps no planner statistics by itself (PostgreSQL's autovacuum does): the
    # service refreshes them at start and this often, so listings keep their index plans
    statistics_refresh_seconds: float = Field(600.0, gt=0)
    # artifact files no row references (overwritten checkpoints) are deleted this often, once
    # older than the grace period (an upload in flight has written its file but not its row)
    artifact_gc_seconds: float = Field(300.0, gt=0)
    artifact_gc_grace_seconds: float = Field(600.0, ge=0)
    # what one uploaded file may make a reader do (beaconlib.limits, docs/security.md): each
    # bound is BEACON_LIMITS__<NAME>, e.g. BEACON_LIMITS__TETAM_READINGS=6000000; a file past
    # one is a 413 naming it, refused before the work
    limits: ReadLimits = Field(default_factory=ReadLimits)
    # uploads read at once per server process (each holds a thread-pool thread and the GIL
    # while it parses); one more is a 503 with Retry-After, never a wait that stalls heartbeats
    max_concurrent_uploads: int = Field(2, ge=1, le=32)

    @field_validator("tokens", mode="before")
    @classmethod
    def _known_scopes(cls, tokens):
        """A scope no token may hold is refused, naming the ones it may (anything that is
        not a mapping of names to lists is left to the field's own validation)."""
        if isinstance(tokens, dict):
            given = {s for scopes in tokens.values() if isinstance(scopes, list | tuple | set | frozenset)
                     for s in scopes if isinstance(s, str)}
            unknown = given - {s.value for s in TOKEN_SCOPES}
            if unknown:
                raise ValueError(f"unknown scope(s) {sorted(map(str, unknown))}; scopes are {', '.join(TOKEN_SCOPES)}")
        return tokens

    @field_validator("tokens", mode="after")
    @classmethod
    def _digests_only(cls, tokens: dict[str, frozenset[Scope]]) -> dict[str, frozenset[Scope]]:
        return {
            key if DIGEST.fullmatch(key) else "sha256:" + token_digest(key): scopes for key, scopes in tokens.items()
        }

    def token_hashes(self) -> dict[str, frozenset[Scope]]:
        """Token digest (hex) -> scopes."""
        return {key.removeprefix("sha256:"): scopes for key, scopes in self.tokens.items()}


@lru_cache
def get_settings() -> Settings:
    return Settings()
