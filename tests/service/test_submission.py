"""Submitting an experiment (service.submission) on both databases, without HTTP: an
Idempotency-Key belongs to the token that used it, a replay returns the experiment it made
and a reused key with another body is refused; a refused spec names its field (the map of
the spec, the swept key of a sweep point) and queues nothing; an accepted one is a run and a
queued job per sweep point."""

from __future__ import annotations

import pytest

from beaconlib import JobState
from service import queries, submission
from service.db import Database
from service.errors import Conflict, SpecInvalid
from service.models import Experiment, Job, Run

SMOKE = {"preset": "smoke", "name": "t"}


def submit(db: Database, body: dict, key: str | None = None):
    with db.session() as session:
        experiment, created = submission.submit_experiment(session, body=body, idempotency_key=key, max_attempts=3)
        return experiment.id, created, [run.id for run in experiment.runs]


def refused(db: Database, body: dict) -> list:
    """The location of the refusal's first error; nothing may have been stored."""
    with db.session() as session, pytest.raises(SpecInvalid) as caught:
        submission.submit_experiment(session, body=body, idempotency_key=None, max_attempts=3)
    with db.session() as session:
        assert session.query(Experiment).count() == session.query(Run).count() == 0
    return caught.value.errors[0]["loc"]


def test_a_scoped_key_belongs_to_its_token():
    first, second = submission.scoped_key("t1", "k"), submission.scoped_key("t2", "k")
    assert first != second
    assert submission.scoped_key("t1", "k") == first  # the same token and key: the same stored key
    assert submission.scoped_key("t1", "other") != first
    assert len(first) == 64 and int(first, 16) >= 0  # a hex digest, never the key itself
    assert submission.scoped_key(None, "k") not in (first, second)
    assert submission.scoped_key("t1", None) is None and submission.scoped_key("t1", "") is None


def test_a_replayed_key_returns_the_experiment_it_made(db):
    body = {"spec": SMOKE, "sweep": {"seed": [0, 1]}}
    key = submission.scoped_key("t1", "k")
    made, created, runs = submit(db, body, key)
    assert created and len(runs) == 2
    again, created_again, runs_again = submit(db, {"sweep": {"seed": [0, 1]}, "spec": dict(SMOKE)}, key)
    assert (again, created_again, runs_again) == (made, False, runs)  # the same body, its keys in another order
    with db.session() as session:
        assert session.query(Experiment).count() == 1 and session.query(Run).count() == 2
    other_token, created_other, _ = submit(db, body, submission.scoped_key("t2", "k"))
    assert created_other and other_token != made


def test_a_reused_key_with_another_body_is_a_conflict(db):
    key = submission.scoped_key("t1", "k")
    submit(db, {"spec": SMOKE}, key)
    with db.session() as session, pytest.raises(Conflict, match="different body"):
        submission.submit_experiment(session, body={"spec": {**SMOKE, "seed": 3}}, idempotency_key=key,
                                     max_attempts=3)
    with db.session() as session:
        assert session.query(Experiment).count() == 1


def test_submissions_without_a_key_are_never_replays(db):
    first, _, _ = submit(db, {"spec": SMOKE})
    second, created, _ = submit(db, {"spec": SMOKE})
    assert created and second != first


def test_an_unknown_map_is_refused_at_the_specs_map(db):
    assert refused(db, {"spec": {**SMOKE, "map": "nowhere"}}) == ["body", "spec", "map"]
    assert refused(db, {"spec": {**SMOKE, "map": "99999"}}) == ["body", "spec", "map"]


def test_a_sweep_points_error_is_at_the_swept_key(db):
    assert refused(db, {"spec": SMOKE, "sweep": {"map": ["map1", "nowhere"]}}) == ["body", "sweep", "map"]
    offset = refused(db, {"spec": SMOKE, "sweep": {"evaluation.offset": [0.01, 2.0]}})  # no evaluation point fits
    assert offset == ["body", "sweep", "evaluation", "offset"]
    lr = refused(db, {"spec": SMOKE, "sweep": {"training.lr": [0.1, -1]}})  # refused by the spec's own validation
    assert lr == ["body", "sweep", "training", "lr"]


def test_a_sweep_points_error_is_at_the_swept_key_that_is_refused_when_several_are_swept(db):
    assert refused(db, {"spec": SMOKE, "sweep": {"seed": [0, 1], "map": ["map1", "nowhere"]}}) == [
        "body", "sweep", "map"]
    lr = refused(db, {"spec": SMOKE, "sweep": {"seed": [0, 1], "training.lr": [0.1, -1]}})
    assert lr == ["body", "sweep", "training", "lr"]  # once: the key, not the key and the field again
    survey = {"kind": "survey", "survey": {"dataset": "nope", "split": {"by": "group", "train": ["a"], "test": ["b"]}}}
    unknown = refused(db, {"spec": survey, "sweep": {"seed": [0, 1], "survey.dataset": ["nope", "other"]}})
    assert unknown == ["body", "sweep", "survey", "dataset"]  # a section's refusal at the swept key under it


def test_a_bad_base_spec_is_refused_at_its_field(db):
    assert refused(db, {"spec": {**SMOKE, "training": {"lr": -1}}}) == ["body", "spec", "training", "lr"]


def test_one_run_and_one_queued_job_per_sweep_point(db):
    body = {"spec": SMOKE, "sweep": {"seed": [1, 2, 3], "map": ["map1", "map2"]}, "priority": 4}
    made, created, runs = submit(db, body)
    assert created and len(runs) == 6
    with db.session() as session:
        rows = session.query(Run, Job).join(Job, Job.run_id == Run.id).filter(Run.experiment_id == made).all()
        points = {(run.sweep_point["seed"], run.sweep_point["map"]) for run, _ in rows}
        assert points == {(s, m) for s in (1, 2, 3) for m in ("map1", "map2")}
        map_ids = {name: queries.maps.resolve(session, ref=name).id for name in ("map1", "map2")}
        for run, job in rows:  # each run is its point applied to the spec
            assert (run.seed, run.spec["seed"]) == (run.sweep_point["seed"],) * 2
            assert (run.spec["map"], run.map_id) == (run.sweep_point["map"], map_ids[run.sweep_point["map"]])
            assert (job.state, job.attempts, job.max_attempts, job.priority) == (JobState.QUEUED, 0, 3, 4)
            assert job.lease_owner is None and job.started_at is None
        experiment = session.get(Experiment, made)
        assert experiment.sweep == body["sweep"] and experiment.submitted == body and experiment.priority == 4
