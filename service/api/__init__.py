"""The REST API's routers, one module per area, their paths relative to ``API_PREFIX``
(defined in ``service.params``, beside the other names the API and the pages share):
``service.app.create_app`` mounts them all under it (``/healthz`` alone lies outside)."""

from service.params import API_PREFIX

__all__ = ["API_PREFIX"]
