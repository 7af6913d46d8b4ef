"""One settings object, read from ``BEACON_*`` environment variables."""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

SCOPES = ("submit", "worker", "admin")


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="BEACON_", extra="ignore")

    database_url: str = "sqlite:///./beacon-lab.db"
    artifact_dir: Path = Path("./artifacts")
    host: str = "127.0.0.1"
    port: int = 8000
    workers: int = Field(1, ge=1, le=64)  # uvicorn server processes sharing the port
    # token -> scopes, e.g. BEACON_TOKENS='{"s3cret": ["submit"], "w0rker": ["worker"]}'
    tokens: dict[str, list[str]] = Field(default_factory=dict)
    anonymous_read: bool = False
    lease_seconds: float = 60.0
    max_attempts: int = 3
    max_body_bytes: int = 10 * 1024 * 1024
    max_artifact_bytes: int = 1024 * 1024 * 1024
    expiry_check_seconds: float = 2.0
    # SQLite keeps no planner statistics by itself (PostgreSQL's autovacuum does): the
    # service refreshes them at start and this often, so listings keep their index plans
    statistics_refresh_seconds: float = Field(600.0, gt=0)

    def token_hashes(self) -> dict[str, frozenset[str]]:
        """Tokens are kept only as SHA-256 digests once read."""
        return {hashlib.sha256(t.encode()).hexdigest(): frozenset(s) for t, s in self.tokens.items()}


@lru_cache
def get_settings() -> Settings:
    return Settings()
