from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Request, Response

from service import actions, queries, submission
from service.api import links
from service.api.deps import DbId, Offset, SessionDep, SettingsDep
from service.api.views import run_summary
from service.auth import ReadAccess, SubmitAccess, token_of
from service.clock import aware
from service.edge import StrictRoute
from service.models import Experiment
from service.params import ListLimit
from service.schemas import ExperimentIn, ExperimentOut, ExperimentSummary, Page

router = APIRouter(prefix="/experiments", tags=["experiments"], route_class=StrictRoute)


def _out(session, experiment: Experiment) -> ExperimentOut:
    rows = queries.experiments.with_maps(session, experiment_id=experiment.id)
    return ExperimentOut(id=experiment.id, name=experiment.name, priority=experiment.priority,
                         spec=experiment.spec, sweep=experiment.sweep, created_at=aware(experiment.created_at),
                         runs=[run_summary(*row) for row in rows])


@router.post("", status_code=201, response_model=ExperimentOut, summary="Submit an experiment",
             responses={**links.EXPERIMENT, 200: {"description": "replayed (same Idempotency-Key and body)"},
                        **links.SUBMIT,
                        **links.errors((409, "the Idempotency-Key was used with a different body, or a "
                                             "submission with it is still in progress (retry)")),
                        **links.BODY})
def submit(body: ExperimentIn, request: Request, session: SessionDep, settings: SettingsDep, response: Response,
           _: SubmitAccess, idempotency_key: Annotated[str | None, Header(max_length=200)] = None):
    """Queue one run per sweep point. Each spec is validated and checked runnable (layouts,
    map, database sizes) before anything is stored; the 201 comes after the commit. A repeated
    ``Idempotency-Key`` from the same token with the same body replays (200)."""
    experiment, created = submission.submit_experiment(
        session, body=body.model_dump(mode="json"),
        idempotency_key=submission.scoped_key(token_of(request), idempotency_key),
        max_attempts=settings.max_attempts,
    )
    if not created:
        response.status_code = 200
    return _out(session, experiment)


@router.get("", response_model=Page[ExperimentSummary], summary="List experiments",
            responses={**links.READ, **links.PARAMETERS})
def list_experiments(session: SessionDep, _: ReadAccess, limit: ListLimit = 50,
                     offset: Offset = 0):
    """Experiments newest first, each with how many runs it has: ``limit`` up to 500 (default
    50) from ``offset``."""
    rows, total = queries.experiments.newest(session, limit=limit, offset=offset)
    items = [ExperimentSummary(id=e.id, name=e.name, priority=e.priority, created_at=aware(e.created_at), runs=runs)
             for e, runs in rows]
    return Page[ExperimentSummary].of(items, total=total, offset=offset, limit=limit)


@router.get("/{experiment_id}", response_model=ExperimentOut, summary="Get an experiment",
            responses={**links.READ, **links.errors((404, "no such experiment")), **links.PARAMETERS})
def get_experiment(experiment_id: DbId, session: SessionDep, _: ReadAccess):
    """The experiment: its normalised base spec, its sweep, and the summary of each run."""
    return _out(session, queries.experiments.get(session, experiment_id=experiment_id))


@router.post("/{experiment_id}/cancel", response_model=ExperimentOut, summary="Cancel an experiment's runs",
             responses={**links.SUBMIT, **links.errors((404, "no such experiment")), **links.PARAMETERS})
def cancel_experiment(experiment_id: DbId, session: SessionDep, _: SubmitAccess):
    """Cancel every run of the experiment: queued runs at once, running ones once their worker
    sees the request (its next heartbeat answers ``cancel_requested``); finished runs stay."""
    experiment = actions.cancel_experiment(session, experiment_id)
    return _out(session, experiment)
