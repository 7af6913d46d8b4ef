"""Inference baselines on a fixed placement: kNN fingerprints, kernel-SVM discs (seed 003)
and two-step ranging (seed 003 Sec. 5.3)."""
