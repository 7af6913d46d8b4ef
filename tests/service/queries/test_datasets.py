"""Dataset data access on PostgreSQL: a submit that has resolved a dataset holds it against
a delete until it commits (the row locks of ``service.queries.datasets``), and a delete that found
the dataset unused holds it against a submit."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from sqlalchemy import text
from sqlalchemy.exc import OperationalError

from beaconlib import Survey
from service import queries
from service.db import Database
from service.errors import SpecInvalid
from service.survey_files import StoredSurvey

SURVEY = Survey(["ap1"], np.zeros((1, 2)), None, None, np.array([[1.0, 2.0]]), None, None,
                np.array(["g"], dtype=object), np.full((1, 1), -50.0))
STORED = StoredSurvey(SURVEY, {"points": ("a" * 64, 10), "transmitters": ("b" * 64, 5)})


@pytest.fixture
def db(pg_migrated_url):
    database = Database(pg_migrated_url)
    with database.session() as session:
        queries.datasets.create_dataset(session, name="d", format="csv", stored=STORED)
    yield database
    database.dispose()


def impatient(session) -> None:
    session.execute(text("SET LOCAL lock_timeout = '200ms'"))  # waiting on a lock fails at once


def test_a_resolved_dataset_cannot_be_deleted_until_the_submit_commits(db):
    with db.session() as submitting:
        assert queries.datasets.resolve_dataset(submitting, ref="d", lock="share").name == "d"
        with pytest.raises(OperationalError, match="lock"), db.session() as deleting:
            impatient(deleting)
            queries.datasets.delete_dataset(deleting, ref="d")
    with db.session() as deleting:  # once the submit is done the delete goes through
        queries.datasets.delete_dataset(deleting, ref="d")


def test_a_dataset_being_deleted_cannot_be_named_by_a_submit(db):
    with db.session() as deleting:
        queries.datasets.delete_dataset(deleting, ref="d")
        with pytest.raises(OperationalError, match="lock"), db.session() as submitting:
            impatient(submitting)
            queries.datasets.resolve_dataset(submitting, ref="1", lock="share")
    with db.session() as submitting, pytest.raises(SpecInvalid):  # and once deleted it is gone
        section = SimpleNamespace(dataset=1, window=None, split=None)  # a spec's survey section, as far as read
        queries.datasets.spec_dataset(submitting, survey=section, prefix=("body", "spec"))


def test_the_summary_row_is_the_surveys(db):
    with db.session() as session:
        record = queries.datasets.resolve_dataset(session, ref="d")
        assert (record.transmitters, record.points, record.groups, record.heard_fraction) == (1, 1, ["g"], 1.0)
        assert (record.x_min, record.y_min, record.x_max, record.y_max) == (1.0, 2.0, 1.0, 2.0)
        assert queries.datasets.dataset_digests(session) == {"a" * 64, "b" * 64}
