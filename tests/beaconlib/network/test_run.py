from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from beaconlib.experiments import run_experiment
from beaconlib.network.kernels import SimulatedSignals, kernel_blocks, signal_matrix
from beaconlib.network.sensors import base_grid, base_noise, base_positions, in_region, unit_grid
from beaconlib.network.svm import solve_no_bias
from beaconlib.results import result_document, validate_result
from beaconlib.specs import parse_spec


def test_coarse_classifier_separates_an_easy_region():
    rng = np.random.default_rng(1)
    base, test = unit_grid(15, 10.0), unit_grid(40, 10.0)
    K = kernel_blocks(SimulatedSignals(np.vstack([base, test]), "gaussian", 1.0, 0.0, rng), 225, "first-tier")
    assert K.delta < 1e-10  # tau = 0: S is a Gaussian kernel matrix, PSD up to rounding
    centre = np.array([5.0, 5.0])
    labels = in_region(base, centre, 4.0)
    coef = solve_no_bias(K.train, np.where(labels, 1.0, -1.0), 1.0).coef[:, 0]
    truth = in_region(test, centre, 4.0)
    wrong = ((K.test @ coef > 0) != truth).sum()
    assert wrong / truth.sum() < 0.25 and truth.sum() > 50


def test_base_grid_is_exact_in_the_coarse_study_and_perturbed_in_the_fine():
    exact = unit_grid(5, 10.0)
    coarse = run_experiment(parse_spec({"kind": "network-localization", "network": {
        "study": "coarse", "base_sensors": 25, "unknown_per_side": 10, "region_radius": 4.0}}))
    assert np.array_equal(np.array(coarse["estimates"]["base"]), exact)
    rng = np.random.default_rng(0)
    fine = base_positions("fine", 25, 10.0, rng)
    assert np.array_equal(fine, exact + np.random.default_rng(0).normal(0.0, 10.0 / (2 * 5), size=(25, 2)))
    assert base_noise(64, 10.0) == pytest.approx(10.0 / 16)
    run = run_experiment(
        parse_spec({"kind": "network-localization", "network": {"base_sensors": 25, "unknown_per_side": 5}})
    )
    assert np.array_equal(np.array(run["estimates"]["base"]), fine)
    # an explicit perturbation overrides the paper's, in either study
    assert np.array_equal(base_positions("fine", 25, 10.0, rng, std=0.0), exact)


def test_the_base_grid_offset_moves_the_sensors_within_their_cells():
    """Seed 003's coarse error depends on where the base grid sits (issue 26): ``base_offset``
    puts each sensor at (i + offset) spacings; 0.5 is the cell-centre grid."""
    spacing = 2.0
    assert np.array_equal(base_grid(25, 10.0, offset=0.5), unit_grid(5, 10.0))
    assert np.allclose(base_grid(25, 10.0, offset=[0.0, 0.25]).min(0), [0.0, 0.25 * spacing])
    coarse = run_experiment(parse_spec({"kind": "network-localization", "network": {
        "study": "coarse", "base_sensors": 25, "unknown_per_side": 10, "region_radius": 4.0, "base_offset": 0.2}}))
    assert np.allclose(np.array(coarse["estimates"]["base"]), base_grid(25, 10.0, offset=0.2))
    with pytest.raises(ValidationError) as err:
        parse_spec({"kind": "network-localization", "network": {"base_grid": "field-edges", "base_offset": 0.2}})
    assert "base_offset applies to the cell-centres" in str(err.value)
    with pytest.raises(ValidationError):
        parse_spec({"kind": "network-localization", "network": {"base_offset": 1.0}})


def test_fine_spec_runs_the_paper_svm_without_intercept_and_the_smallest_delta():
    spec = {"kind": "network-localization", "network": {"base_sensors": 25, "unknown_per_side": 6,
                                                       "kernel": "first-tier", "radius": 2.5, "intercept": False}}
    m = run_experiment(parse_spec(spec))["metrics"]
    rng = np.random.default_rng(0)
    base = base_positions("fine", 25, 10.0, rng)
    S = signal_matrix(np.vstack([base, unit_grid(6, 10.0)]), "gaussian", 2.0, 0.2, rng)
    lam = np.linalg.eigvalsh((S[:25, :25] + S[:25, :25].T) / 2)[0]
    assert m["delta"] == pytest.approx(-lam, rel=1e-10) and m["solver_converged"] == 1
    assert m["solver_max_violation"] < 1e-6
    with_bias = run_experiment(parse_spec({**spec, "network": {**spec["network"], "intercept": True, "delta": 1.0}}))
    assert with_bias["metrics"]["delta"] == 1.0 and "solver_sweeps" not in with_bias["metrics"]


def test_simulated_studies_default_to_an_intercept_and_the_fine_one_to_the_second_tier(tmp_path):
    """Issue 26: with an intercept the support vectors are the few sensors near the region
    (n_s << n, as the paper says); the literal Eq. 2-4 form stays as ``intercept: false``.
    The third tier leaves sensors unclaimed at n = 25: the second is the fine default."""
    fine = parse_spec({"kind": "network-localization", "network": {}}).network
    coarse = parse_spec({"kind": "network-localization", "network": {"study": "coarse"}}).network
    assert (fine.intercept, fine.kernel) == (True, "second-tier") and (coarse.intercept, coarse.kernel) == (
        True,
        "third-tier",
    )
    stored = parse_spec({"kind": "network-localization", "network": {}}).model_dump(mode="json")["network"]
    assert stored["intercept"] is True and stored["kernel"] == "second-tier"  # a stored spec says what ran
    for name in ("s.csv", "b.csv"):
        (tmp_path / name).write_text("0\n")
    measured = parse_spec({"kind": "network-localization", "network": {
        "signal_csv": str(tmp_path / "s.csv"), "base_positions_csv": str(tmp_path / "b.csv")}}).network
    assert measured.intercept is False
    assert parse_spec({"kind": "network-localization", "network": {"intercept": False}}).network.intercept is False


def test_the_fine_study_splits_its_error_between_the_edge_band_and_the_interior():
    """Issue 26 (Fig. 7 at n = 25): the sensors within 1 unit of the border are 36 % of the
    20 x 20 grid; their mean error and the interior's are reported apart."""
    result = run_experiment(parse_spec({"kind": "network-localization", "network": {"base_sensors": 25}}))
    m = result["metrics"]
    truth, est = np.array(result["estimates"]["true"]), np.array(result["estimates"]["estimated"])
    edge = (np.minimum(truth, 10.0 - truth) <= 1.0).any(1)
    errors = np.linalg.norm(est - truth, axis=1)
    assert m["edge_fraction"] == pytest.approx(0.36)
    assert m["mean_error_edge"] == pytest.approx(errors[edge].mean())
    assert m["mean_error_interior"] == pytest.approx(errors[~edge].mean())
    assert m["mean_error"] == pytest.approx(0.36 * m["mean_error_edge"] + 0.64 * m["mean_error_interior"])


def test_the_text_as_written_cannot_reach_fig7_at_n25_even_noise_free():
    """Issue 26: the set-up as read (second tier, sigma 2, base grid at the cell centres,
    discs over the base sensors' box, no intercept) with tau = 0 and the grid unperturbed
    draws nothing (every seed gives the same network), and its best mean error over the
    tuning grid of k and R (benchmarks/kernel_fine.py --noise-free) stays above Fig. 7's
    0.4672."""
    def mean_error(seed, k, radius):
        network = {"base_sensors": 25, "kernel": "second-tier", "intercept": False, "tau": 0.0, "base_noise": 0.0,
                   "discs_per_side": k, "radius": radius}
        return run_experiment(parse_spec({"kind": "network-localization", "seed": seed,
                                          "network": network}))["metrics"]["mean_error"]

    errors = {(k, r): mean_error(0, k, r) for k in (10, 15, 20) for r in (1.25, 1.5, 2.0, 2.5, 3.0)}
    best = min(errors, key=errors.get)
    assert mean_error(7, *best) == errors[best]  # noise-free: nothing drawn
    assert errors[best] > 0.4672


def test_fine_grained_simulation_from_a_spec():
    spec = parse_spec({"kind": "network-localization", "network": {"base_sensors": 64, "unknown_per_side": 10}})
    result = run_experiment(spec)
    m = result["metrics"]
    assert m["num_unknown"] == 100 and m["mean_error"] < 1.5  # field is 10 x 10
    assert len(result["estimates"]["estimated"]) == 100
    assert 0 <= m["unclaimed"] <= 100 and m["mean_error_claimed"] is not None
    validate_result(result_document(result))


def test_real_signal_matrix_from_csv(tmp_path):
    rng = np.random.default_rng(2)
    base, unknown = unit_grid(5, 40.0), rng.uniform(5, 35, (9, 2))
    S = signal_matrix(np.vstack([base, unknown]), "gaussian", 200.0, 0.01, rng)
    np.savetxt(tmp_path / "s.csv", S, delimiter=",")
    np.savetxt(tmp_path / "b.csv", base, delimiter=",")
    spec = parse_spec({"kind": "network-localization", "network": {
        "signal_csv": str(tmp_path / "s.csv"), "base_positions_csv": str(tmp_path / "b.csv"),
        "discs_per_side": 5, "radius": 12.0}})
    result = run_experiment(spec)
    est = np.array(result["estimates"]["estimated"])
    assert est.shape == (9, 2) and np.linalg.norm(est - unknown, axis=1).mean() < 12


def test_coarse_study_on_a_real_signal_matrix(tmp_path):
    """Regression: ``study: coarse`` with ``signal_csv`` crashed on the missing truth. A
    measured matrix has no positions for the unknown sensors: the result says which ones
    the classifier puts in the region (centred on the base sensors' bounding box) and the
    base sensors' training error, and no error against a truth."""
    rng = np.random.default_rng(3)
    base, unknown = unit_grid(15, 10.0), rng.uniform(0.5, 9.5, (300, 2))
    S = signal_matrix(np.vstack([base, unknown]), "gaussian", 1.0, 0.0, rng)
    np.savetxt(tmp_path / "s.csv", S, delimiter=",")
    np.savetxt(tmp_path / "b.csv", base, delimiter=",")
    spec = parse_spec({"kind": "network-localization", "network": {
        "study": "coarse", "signal_csv": str(tmp_path / "s.csv"), "base_positions_csv": str(tmp_path / "b.csv"),
        "kernel": "first-tier", "region_radius": 4.0, "C": 100.0}})
    result = run_experiment(spec)
    m, est = result["metrics"], result["estimates"]
    assert m["num_base_sensors"] == 225 and m["num_unknown"] == 300
    assert (m["region_centre_x"], m["region_centre_y"]) == pytest.approx((5.0, 5.0))
    assert not {"misclassified", "test_error", "failure_rate"} & set(m) and "true" not in est
    predicted = np.array(est["inside_predicted"])
    assert predicted.shape == (300,) and m["predicted_inside"] == predicted.sum()
    assert 0 <= m["training_error"] < 0.1
    truth = in_region(unknown, np.array([5.0, 5.0]), 4.0)  # known to the test only
    assert truth.sum() > 10 and (predicted & truth).sum() >= 0.7 * truth.sum()  # most of the region found
    assert (predicted == truth).mean() > 0.95
    validate_result(result_document(result))


def test_coarse_simulation_reports_errors_against_the_truth():
    spec = parse_spec({"kind": "network-localization", "network": {
        "study": "coarse", "base_sensors": 225, "unknown_per_side": 20, "sigma": 1.0, "tau": 0.0,
        "kernel": "first-tier", "region_radius": 4.0, "C": 100.0}})
    result = run_experiment(spec)
    m = result["metrics"]
    assert m["failure_rate"] < 0.1 and m["misclassified"] == round(m["failure_rate"] * 400)
    assert len(result["estimates"]["true"]) == len(result["estimates"]["inside_predicted"]) == 400


def test_coarse_run_with_many_sensors_stays_within_a_memory_bound():
    """225 base and 3,600 unknown sensors: the N x N signal matrix alone would take 117 MB
    (and the old eigendecomposition several times that); the run holds the two kernel
    blocks and a chunk of rows. (The 15 x 15 / 100 x 100 example: benchmarks/kernel_coarse.py.)"""
    import tracemalloc

    spec = parse_spec({"kind": "network-localization", "network": {
        "study": "coarse", "base_sensors": 225, "unknown_per_side": 60, "sigma": 1.0, "tau": 0.0,
        "kernel": "first-tier", "region_radius": 2.0}})
    whole = 8 * (225 + 3600) ** 2
    tracemalloc.start()
    try:
        result = run_experiment(spec)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 0.4 * whole, f"peak {peak / 1e6:.0f} MB"
    assert result["metrics"]["num_unknown"] == 3600 and result["metrics"]["test_error"] < 0.5
