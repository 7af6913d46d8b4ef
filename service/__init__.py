"""Beacon Lab service: REST API, database, job queue and artifact store."""
