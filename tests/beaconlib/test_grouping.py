"""The one partitioner of runs that can train as one (beaconlib.grouping.partition, the
facade's group_specs), as both its callers use it, and a run's Outcome as the service's
job state."""

from __future__ import annotations

import pytest

from beaconlib import Cancelled, JobState, Outcome, group_key, group_specs, parse_spec


def spec(seed=0, **extra):
    return parse_spec({"preset": "smoke", "seed": seed, "placement": {"kind": "learned"}, **extra})


A = [spec(s) for s in range(5)]  # one group key
B = spec(0, channels=4)  # another
KNN = spec(0, placement={"kind": "fixed", "layout": "grid", "count": 9}, inference={"kind": "knn"})  # none


def test_the_specs_share_what_the_cases_say():
    assert len({group_key(s) for s in A}) == 1 and group_key(B) not in (group_key(A[0]), None)
    assert group_key(KNN) is None


def test_a_sweep_is_cut_into_groups_of_at_most_its_size_in_order_of_first_appearance():
    # beacon-worker run: a sweep's points, --group 2
    specs = [A[0], B, A[1], KNN, A[2], A[3], B, A[4]]
    assert group_specs(specs, 2) == [[0, 2], [1, 6], [3], [4, 5], [7]]
    assert group_specs(specs, 1) == [[i] for i in range(len(specs))]
    assert group_specs(specs, 64) == [[0, 2, 4, 5, 7], [1, 6], [3]]
    assert group_specs([], 4) == []


def test_a_claim_is_cut_by_map_and_starting_iteration_too_and_has_no_size():
    # beacon-worker serve: the jobs of one claim (their number bounded by the claim)
    specs = [A[0], A[1], A[2], A[3], KNN, A[4]]
    also = [(1, 0), (1, 0), (2, 0), (1, 40), (1, 0), (1, 0)]
    assert group_specs(specs, also=also) == [[0, 1, 5], [2], [3], [4]]
    assert group_specs(A, also=[(1, 0)] * 5) == [[0, 1, 2, 3, 4]]


@pytest.mark.parametrize("size,also,match", [(0, None, "at least 1"), (2, [(1, 0)], "one 'also' value per spec")])
def test_a_wrong_call_is_refused(size, also, match):
    with pytest.raises(ValueError, match=match):
        group_specs(A[:2], size, also=also)


@pytest.mark.parametrize("ended,outcome", [
    (True, Outcome.FINISHED), ({"metrics": {"rmse": 0.1}}, Outcome.FINISHED),
    (False, Outcome.STOPPED), (Cancelled({"iteration": 3}), Outcome.STOPPED),
    (ValueError("boom"), Outcome.FAILED), (OSError("disk full"), Outcome.FAILED),
])
def test_an_end_is_one_outcome(ended, outcome):
    assert Outcome.of(ended) is outcome


@pytest.mark.parametrize("outcome,cancel_requested,state", [
    (Outcome.FINISHED, False, JobState.SUCCEEDED), (Outcome.FINISHED, True, JobState.SUCCEEDED),
    (Outcome.FAILED, False, JobState.FAILED), (Outcome.FAILED, True, JobState.FAILED),
    (Outcome.STOPPED, True, JobState.CANCELLED), (Outcome.STOPPED, False, JobState.QUEUED),
])
def test_an_outcome_is_told_to_the_service_as_a_job_state(outcome, cancel_requested, state):
    assert outcome.state(cancel_requested=cancel_requested) is state
