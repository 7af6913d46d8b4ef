from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from beaconlib import BeaconLabError, check_runnable, parse_spec, run_experiment, validate_result
from beaconlib.nbp.run import build_trainer
from beaconlib.placement.run import bound_report, optimized_design
from beaconlib.sim.plans import office_plan
from tests.beaconlib.placement.test_optimize import PLAN

FAST = {"preset": "smoke", "channels": 3, "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.02}},
        "evaluation": {"failure_draws": 1}}


def spec(placement, **extra):
    return parse_spec({**FAST, "placement": placement, **extra})


@pytest.mark.parametrize("placement,needle", [
    ({"kind": "optimized"}, "needs 'count'"),
    ({"kind": "fixed", "layout": "grid", "count": 4, "target": 0.1}, "placement.target applies to kind 'optimized'"),
    ({"kind": "fixed", "layout": "grid", "count": 4, "robust": True}, "placement.robust applies"),
    ({"kind": "optimized", "count": 4, "layout": "grid"}, "chooses its beacons"),
    ({"kind": "optimized", "count": 4, "init": "optimized"}, "placement.init applies to kind 'learned'"),
    ({"kind": "learned", "init": "optimized"}, "needs 'count' or 'budget'"),
    ({"kind": "optimized", "count": 4, "objective": "e-optimal"}, "objective"),
    ({"kind": "optimized", "count": 4, "front": [0]}, "front"),
])
def test_every_engine_field_is_checked_with_its_name(placement, needle):
    with pytest.raises(ValidationError) as caught:
        spec(placement)
    assert needle in str(caught.value)


def test_a_locked_beacons_channel_must_exist():
    with pytest.raises(ValidationError, match=r"placement.locked.0.channel must be < channels \(3\)"):
        spec({"kind": "optimized", "count": 2, "locked": [{"x": 0.1, "y": 0.1, "channel": 5}]})


@pytest.mark.parametrize("placement,extra,field", [
    ({"kind": "optimized", "count": 500}, {}, "placement.count"),
    ({"kind": "optimized", "count": 4, "front": [2, 500]}, {}, "placement.front.1"),
    ({"kind": "optimized", "count": 4, "locked": [{"x": 3.0, "y": 0.1, "channel": 0}]}, {}, "placement.locked.0"),
    ({"kind": "optimized", "count": 4, "locked_run": 7}, {}, "placement.locked_run"),
    ({"kind": "optimized", "count": 4}, {"inference": {"kind": "ranging"}}, "inference.kind"),
])
def test_what_the_map_decides_is_refused_before_any_work(placement, extra, field):
    with pytest.raises(BeaconLabError) as caught:
        check_runnable(parse_spec({**FAST, "placement": placement, **extra}), PLAN)
    assert caught.value.field == field


def test_the_method_label_says_what_the_engine_was_asked():
    assert spec({"kind": "optimized", "count": 8}).method_label == "optimized(8)/knn"
    assert spec({"kind": "optimized", "target": 0.05, "objective": "p75"}).method_label == \
        "optimized[p75](<=0.05)/knn"
    locked = spec({"kind": "optimized", "count": 2, "robust": True, "locked": [{"x": 0.1, "y": 0.1, "channel": 0}]})
    assert locked.method_label == "optimized-robust(+2)/knn"


@pytest.mark.slow  # a real run: scikit-learn's kNN asks the CPU count of a process (docs/testing.md)
def test_an_optimized_run_reports_its_design_its_failures_and_chance():
    doc = run_experiment(spec({"kind": "optimized", "count": 4}), plan=PLAN)
    validate_result(doc)
    m = doc["metrics"]
    assert m["num_beacons"] == 4 and len(doc["failures"]["rmse"]) == 4
    assert m["rmse"] < 0.5 * m["chance_rmse"]  # a placement whose localizer localizes
    assert doc["design"]["bound"] == pytest.approx(m["crlb_bound"], rel=1e-6)
    assert m["failure_worst_bound"] > m["crlb_bound"] and m["failure_worst_rmse"] > m["failure_none_rmse"]
    assert doc["spec"]["placement"]["kind"] == "optimized"


def test_every_placement_reports_its_bound_and_chance_and_a_removed_beacon_raises_the_worst_case():
    s = spec({"kind": "optimized", "count": 5})
    design = optimized_design(s, PLAN)
    placement = {"channels": 3, "beacons": [{"x": float(x), "y": float(y), "channel": int(c)}
                                            for (x, y), c in zip(design.positions, design.channel, strict=True)]}
    metrics, failures = bound_report(s, PLAN, placement)
    assert metrics["crlb_bound"] == pytest.approx(design.bound, rel=1e-9)
    assert metrics["failure_worst_bound"] > metrics["crlb_bound"] and len(failures["bound"]) == 5
    fewer = {**placement, "beacons": placement["beacons"][1:]}
    assert bound_report(s, PLAN, fewer)[0]["crlb_bound"] > metrics["crlb_bound"]


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_a_warm_start_puts_the_layer_on_the_optimized_layout():
    s = parse_spec({"preset": "smoke", "channels": 3, "placement": {"kind": "learned", "init": "optimized",
                                                                    "count": 5}})
    trainer = build_trainer(s, PLAN, "cpu")
    start = trainer.placement()
    design = optimized_design(s, PLAN, count=5)
    np.testing.assert_allclose(np.sort(start.positions, 0), np.sort(design.positions, 0))
    assert trainer.design["bound"] == pytest.approx(design.bound)


def test_generated_office_plans_are_seeded_and_differ():
    a, b, c = office_plan(3), office_plan(3), office_plan(4)
    np.testing.assert_array_equal(a.walls, b.walls)
    assert (a.width, len(a.walls)) != (c.width, len(c.walls)) or not np.array_equal(a.walls, c.walls)
    assert 0.8 <= a.width <= 1.0 and 0.5 <= a.height <= 0.7 and len(a.walls) > 8 and a.num_sites == 625


@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_two_beacons_failed_at_once_cost_more_than_one_and_bound_and_localizer_share_the_sets():
    """``evaluation.failure_k = 2``: every pair of a 5-beacon layout (10 sets) is failed, the
    bound and the localizer on the same pairs; the worst pair is worse than the worst single."""
    one = run_experiment(spec({"kind": "optimized", "count": 5}), plan=PLAN)
    two = run_experiment(spec({"kind": "optimized", "count": 5},
                              evaluation={"failure_draws": 1, "failure_k": 2}), plan=PLAN)
    validate_result(two)
    f = two["failures"]
    assert f["k"] == 2 and f["sets"] == [list(c) for c in __import__("itertools").combinations(range(5), 2)]
    assert len(f["rmse"]) == len(f["bound"]) == 10 and two["metrics"]["failure_k"] == 2
    assert two["metrics"]["failure_worst_bound"] > one["metrics"]["failure_worst_bound"]
    assert two["metrics"]["failure_worst_rmse"] > one["metrics"]["failure_worst_rmse"]
    assert "failure_k" not in one["metrics"] and "sets" not in one["failures"]


def test_many_sets_are_drawn_with_the_seed_and_never_repeat():
    from beaconlib.sim.evaluation import MAX_FAILURE_SETS, failure_sets

    drawn = failure_sets(20, 3, seed=4)  # 1,140 triples: 64 drawn
    assert len(drawn) == MAX_FAILURE_SETS == len(set(drawn)) and drawn == failure_sets(20, 3, seed=4)
    assert drawn != failure_sets(20, 3, seed=5) and all(len(set(c)) == 3 for c in drawn)
    assert failure_sets(4, 1, 0) == [(0,), (1,), (2,), (3,)]
    with pytest.raises(ValidationError, match="failure_k"):
        parse_spec({**FAST, "evaluation": {"failure_k": 4}})
