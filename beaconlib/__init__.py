"""Beacon Lab science core: maps, RF propagation, placement layers, localizers, training,
baselines, CRLB selection, evaluation and the shared experiment-spec models.

Depends on numpy, torch, scipy and scikit-learn only.
"""

__version__ = "0.1.0"
