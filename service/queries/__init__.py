"""The database's reads and small writes, one module per entity: ``maps``, ``experiments``,
``runs``, ``artifacts``, ``jobs`` (the queue's views; claiming and leases are
``service.queue``'s), ``datasets``. Each returns rows (ORM records, or a row dataclass where a
listing reads columns only) that the API routers and the pages both use: a listing is
written once, and what a column means is said where it is read. Keyword-only arguments."""

from service.queries import artifacts, datasets, experiments, jobs, maps, runs

__all__ = ["artifacts", "datasets", "experiments", "jobs", "maps", "runs"]
