"""``propagation: {fit: ...}`` in a localization spec: the shared path-loss fit of a survey
sets the simulator's constants (``beaconlib.survey.fit.rf_model``: power =
10^((dBm - ref_dBm) / 10), p0 from P0 at 1 m, zeta = n, beta = 10^(-W / 10), dmin = d0,
noise_std from the fit's sigma at the median reading), and the run goes on as any
localization run with them written into its spec's ``propagation`` section.

The fit is in metres with the walls of the run's floor plan, so the map must be the
survey's, in metres, and the survey in its frame; the training lattice, the evaluation grid
and the kNN fingerprint step are then in metres too (the presets are tuned for maps 1 wide:
set them for the building). Constants the spec gives beside ``fit`` win over the fitted ones.
The fit's floor term has no place here: the run's map is one floor (sim-to-real is where a
survey's floors enter the simulator)."""

from __future__ import annotations

import numpy as np

from beaconlib.errors import BeaconLabError
from beaconlib.sim.maps import FloorPlan
from beaconlib.specs import ExperimentSpec
from beaconlib.survey.dataset import Survey
from beaconlib.survey.fit import PathLossFit, fit_path_loss, rf_model
from beaconlib.survey.run import check_on_plan, load_dataset

__all__ = ["fitted_spec"]


def fitted_spec(spec: ExperimentSpec, plan: FloorPlan | None,
                survey: Survey | None = None) -> tuple[ExperimentSpec, PathLossFit | None]:
    """(``spec`` with the fitted constants in ``propagation``, the fit); unchanged and None
    without ``propagation.fit``. ``survey``: the dataset when already loaded."""
    f = spec.propagation.fit
    if f is None:
        return spec, None
    if plan is None:
        raise BeaconLabError("map", "propagation.fit needs the survey's floor plan")
    if survey is None:
        if isinstance(f.dataset, int):
            raise BeaconLabError("propagation.fit.dataset", "a dataset id needs the service: the worker passes the "
                                 "survey it downloads; for a local run give the dataset's path")
        survey = load_dataset(f.dataset, f.format, f.window)
    if f.groups is not None:
        unknown = sorted(set(f.groups) - set(survey.groups))
        if unknown:
            raise BeaconLabError(
                "propagation.fit.groups", f"unknown group(s) {unknown}; the survey has {survey.groups}"
            )
        survey = survey.subset(np.isin(survey.group, f.groups))
    check_on_plan(survey, plan)
    fit = fit_path_loss(survey, plan, shared=True, loss=f.loss, d0=f.d0)
    rf = rf_model(fit)
    fitted = {k: float(v) for k, v in rf.params().items()}
    propagation = spec.propagation.model_copy(update={**fitted, **spec.propagation.overrides()})
    return spec.model_copy(update={"propagation": propagation}), fit
