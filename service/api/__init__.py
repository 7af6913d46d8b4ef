"""The REST API's routers, one module per area, their paths relative to ``API_PREFIX``:
``service.app.create_app`` mounts them all under it (``/healthz`` alone lies outside).

This module imports nothing, so ``service.auth`` can read the prefix from it although the
routers import ``service.auth``."""

API_PREFIX = "/api/v1"
