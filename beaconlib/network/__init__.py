"""Seed 003: kernel (SVM) localization of a sensor network straight from signal strengths:
sensor layouts and the coarse region (``sensors``), the signal matrix and the three kernel
tiers (``kernels``), the fine-grained disc classifiers (``discs``) and a run from a spec
(``run``)."""
