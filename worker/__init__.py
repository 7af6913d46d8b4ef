"""Beacon Lab worker: runs specs locally or from the service's queue, writes Rerun recordings."""
