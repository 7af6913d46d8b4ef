"""A refusal past request validation still names the field: the library's errors carry
their place as data (``BeaconLabError.loc``), which the routers prefix with where the value
was, and nothing re-splits a dotted string."""

from __future__ import annotations

import pytest

from tests.service.helpers import SMOKE, SUBMIT


def first_loc(res) -> list:
    assert res.status_code == 422, res.text
    return res.json()["detail"][0]["loc"]


@pytest.mark.parametrize("spec,loc", [
    ({"placement": {"kind": "fixed", "layout": "nbp:nope"}}, ["body", "spec", "placement", "layout"]),
    ({"evaluation": {"offset": 2.0}}, ["body", "spec", "evaluation", "offset"]),
])
def test_an_unrunnable_spec_is_refused_at_its_field(client, spec, loc):
    assert first_loc(client.post("/api/v1/experiments", headers=SUBMIT, json={"spec": {**SMOKE, **spec}})) == loc


@pytest.mark.parametrize("sweep,loc", [
    ({"training..lr": [1]}, ["body", "sweep", "training", "", "lr"]),
    ({"training.": [1]}, ["body", "sweep", "training", ""]),
])
def test_a_sweep_that_cannot_expand_is_refused_at_its_path(client, sweep, loc):
    assert first_loc(client.post("/api/v1/experiments", headers=SUBMIT, json={"spec": SMOKE, "sweep": sweep})) == loc


def test_a_map_is_refused_at_its_wall_and_a_drawing_as_a_whole(client):
    body = {"name": "lab", "width": 2.0, "height": 1.0, "walls": [[0, 0.5, 1.5, 0.5], [0, 0, 5, 0]],
            "sites": {"nx": 4, "ny": 2}}
    assert first_loc(client.post("/api/v1/maps", json=body, headers=SUBMIT)) == ["body", "walls", "1"]
    svg = client.post("/api/v1/maps/upload?name=broken&format=svg&scale=0.001", files={"file": ("f.svg", b"<svg")},
                      headers=SUBMIT)
    assert first_loc(svg) == ["body", "file"]  # "svg": the file itself, not a place in it
