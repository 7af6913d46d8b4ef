"""A probabilistic fingerprint method: a Gaussian-process map of each transmitter's signal
strength over the floor, and each test fingerprint's likelihood over position from them.

The training fingerprints are averaged per surveyed position (and floor); one scikit-learn
``GaussianProcessRegressor`` is fitted to all transmitters' maps at once (a constant times an
RBF over x, y and the floor, plus white noise: one kernel shared by the transmitters, its
hyper-parameters by the marginal likelihood of the training part alone). A test fingerprint
r is then scored at every cell of a lattice over the training area (``cell`` metres, on
each floor the training part has): log L(g) = sum over the heard t of
log N(r_t; mu_t(g), s_t(g)^2 + s_w^2),
where mu and s are the GP's prediction at g and s_w^2 the spread of single windows about
their position's mean (a window is noisier than the mean the GP was fitted to). The
estimate is the posterior mean over the cells (a flat prior), restricted to the test point's
(estimated) floor when the survey has floors. A reading not heard
is left out of the likelihood (and a position where a transmitter was never heard takes its
neighbours' map value): "not heard" says little about where a receiver is."""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from beaconlib import interrupt
from beaconlib.survey.dataset import Survey
from beaconlib.survey.methods import MISSING_DBM

MAX_POSITIONS = 1500  # surveyed positions the GP is fitted to at most (O(n^3)); more: drawn at random
MAX_CELLS = 20_000  # lattice cells at most (all floors together): a larger area takes coarser cells
CELL_CHUNK = 4096  # lattice cells predicted at once (the GP's cross-kernel is cells x positions)
FLOOR_SCALE_M = 10.0  # a floor counts as this many metres in the kernel's distance
CHUNK = 256  # test fingerprints scored at once


IMPUTE_NEIGHBOURS = 3  # positions whose heard mean fills one where a transmitter was never heard


def _positions(train: Survey, missing_dbm: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, float]:
    """(inputs (P, 3): x, y, floor x FLOOR_SCALE_M; the mean heard strength of each
    transmitter at each position (P, T); the mean within-position variance of single heard
    windows, dB^2). A transmitter never heard at a position takes the mean of its heard
    means at the ``IMPUTE_NEIGHBOURS`` nearest positions that heard it (``missing_dbm`` where
    none did): a map fitted to -110 dBm holes would predict holes everywhere around them.
    At most ``MAX_POSITIONS`` positions, drawn at random past it, before anything is
    compared pairwise."""
    floor = np.zeros(len(train)) if train.floor is None else np.asarray(train.floor, dtype=np.float64)
    keys = np.column_stack([np.round(train.xy, 3), floor])
    unique, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    heard = np.isfinite(train.rssi)
    values = np.where(heard, train.rssi, 0.0)
    sums = np.zeros((len(unique), values.shape[1]))
    counts = np.zeros_like(sums)
    np.add.at(sums, inverse, values)
    np.add.at(counts, inverse, heard.astype(np.float64))
    with np.errstate(invalid="ignore", divide="ignore"):
        means = sums / counts
    deviations = np.where(heard, train.rssi - means[inverse], np.nan)
    spread = float(np.nanmean(deviations**2)) if np.isfinite(deviations).any() else 0.0
    inputs = np.column_stack([unique[:, :2], unique[:, 2] * FLOOR_SCALE_M])
    if len(inputs) > MAX_POSITIONS:
        keep = np.sort(np.random.default_rng(seed).choice(len(inputs), MAX_POSITIONS, replace=False))
        inputs, means = inputs[keep], means[keep]
    for t in range(means.shape[1]):
        known = np.flatnonzero(np.isfinite(means[:, t]))
        holes = np.flatnonzero(~np.isfinite(means[:, t]))
        if not len(known):
            means[:, t] = missing_dbm
        elif len(holes):
            distance = np.linalg.norm(inputs[holes][:, None] - inputs[known][None], axis=-1)  # holes x known
            near = np.argsort(distance, axis=1)[:, :IMPUTE_NEIGHBOURS]
            means[holes, t] = means[known[near], t].mean(1)
    return inputs, means, spread


def lattice(train: Survey, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(cells (G, 2), their floor (G,)): the training positions' box, 1 m wider, at ``cell``
    metres (coarser where that would pass ``MAX_CELLS``), on each floor the training part has
    (one floor 0 without floors)."""
    lo, hi = train.xy.min(0) - 1.0, train.xy.max(0) + 1.0
    floors = [0.0] if train.floor is None else sorted(set(np.asarray(train.floor, dtype=np.float64).tolist()))
    cell = max(cell, float(np.sqrt(np.prod(hi - lo) * len(floors) / MAX_CELLS)))
    xs = np.arange(lo[0] + cell / 2, hi[0], cell)
    ys = np.arange(lo[1] + cell / 2, hi[1], cell)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    cells = np.concatenate([grid] * len(floors))
    return cells, np.repeat(np.asarray(floors, dtype=np.float64), len(grid))


def gp_fingerprint(train: Survey, test: Survey, *, seed: int = 0, missing_dbm: float = MISSING_DBM,
                   cell: float = 0.5, floor: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """(estimates (N, 2), extras): see the module. ``floor``: each test point's estimated
    floor (None: no floors, or all floors are searched)."""
    inputs, means, spread = _positions(train, missing_dbm, seed)
    kernel = (ConstantKernel(1.0, (1e-2, 1e2)) * RBF([3.0, 3.0, FLOOR_SCALE_M], (0.3, 100.0))
              + WhiteKernel(0.1, (1e-4, 10.0)))
    model = GaussianProcessRegressor(kernel, normalize_y=True, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(inputs, means)
    interrupt.check()
    cells, cell_floor = lattice(train, cell)
    grid_inputs = np.column_stack([cells, cell_floor * FLOOR_SCALE_M])
    mu, sd = [], []
    for start in range(0, len(grid_inputs), CELL_CHUNK):  # (cells, T) each: the cross-kernel stays small
        interrupt.check()
        m, d = model.predict(grid_inputs[start:start + CELL_CHUNK], return_std=True)
        mu.append(m.reshape(len(m), -1))
        sd.append(d.reshape(len(d), -1) if d.ndim == 2 else np.repeat(d[:, None], means.shape[1], 1))
    mu, sd = np.concatenate(mu), np.concatenate(sd)
    variance = sd**2 + spread  # a window about its position's mean, on top of the map's own uncertainty
    inv = 1.0 / variance  # (G, T)
    # a reading not heard says little about where one is, and a transmitter the training part
    # never heard has no map (a flat missing_dbm): both are left out of the likelihood
    heard = np.isfinite(test.rssi) & np.isfinite(train.rssi).any(0)[None]
    r = np.where(heard, test.rssi, 0.0)  # (N, T)
    h = heard.astype(np.float64)
    log_var = np.log(2 * np.pi * variance)  # (G, T)
    estimates = np.empty((len(r), 2))
    for start in range(0, len(r), CHUNK):
        interrupt.check()
        block, mask = r[start:start + CHUNK], h[start:start + CHUNK]
        # sum over the heard t of (r - mu)^2 / var + log(2 pi var), expanded as matrix products
        quad = (block**2) @ inv.T - 2 * block @ (mu * inv).T + mask @ (mu**2 * inv).T
        log_l = -0.5 * (quad + mask @ log_var.T)  # (n, G)
        if floor is not None:
            log_l = np.where(cell_floor[None] == np.asarray(floor[start:start + CHUNK], dtype=np.float64)[:, None],
                             log_l, -np.inf)
            log_l = np.where(np.isfinite(log_l).any(1, keepdims=True), log_l, -0.5 * (quad + mask @ log_var.T))
        weights = np.exp(log_l - log_l.max(1, keepdims=True))
        estimates[start:start + CHUNK] = weights @ cells / weights.sum(1, keepdims=True)
    length = model.kernel_.k1.k2.length_scale
    return estimates, {"gp_length_scale_m": float(np.mean(length[:2])), "gp_positions": int(len(inputs)),
                       "gp_cells": int(len(cells)), "gp_window_sd_db": float(np.sqrt(spread))}
