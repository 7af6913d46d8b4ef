"""The Datasets page's picture over HTTP (the real app, SQLite and PostgreSQL): a dataset's
transmitters and points where the survey put them, grey until a survey run has scored it,
then its test points in the colours of that run's errors, with the walls of the run's plan;
the page shows each picture and links the run that scored it."""

from __future__ import annotations

import io
import math

import numpy as np
from PIL import Image

from beaconlib import parse_spec, read_survey
from beaconlib.survey.run import run_survey
from service import render
from tests.service.helpers import ADMIN, SUBMIT, claim, hand_in, sign_in_form, submit

TRANSMITTERS = [("ap1", 0.5, 0.5), ("ap2", 9.5, 0.5), ("ap3", 5.0, 6.5)]
POINTS = [(x, y, "day1" if (i % 3) else "day2")
          for i, (x, y) in enumerate([(1, 2), (2, 5), (3, 1), (4, 4), (5, 2), (6, 5), (7, 1), (8, 4), (9, 2),
                                      (2, 3), (6, 3), (8, 6)])]
EMPTY_AT = (2.5, 6.0)  # on the floor, far from every marker


def csv_pair() -> tuple[str, str]:
    transmitters = "id,x,y\n" + "".join(f"{t},{x},{y}\n" for t, x, y in TRANSMITTERS)
    rows = []
    for x, y, group in POINTS:
        rssi = [-40 - 20 * math.log10(1 + math.hypot(x - tx, y - ty)) for _, tx, ty in TRANSMITTERS]
        rows.append(f"{x},{y},{group}," + ",".join(f"{r:.1f}" for r in rssi) + "\n")
    return "x,y,group," + ",".join(t for t, _, _ in TRANSMITTERS) + "\n" + "".join(rows), transmitters


def upload(client, name="office") -> dict:
    points, transmitters = csv_pair()
    res = client.post("/api/v1/datasets", params={"name": name}, headers=SUBMIT,
                      files={"points": ("points.csv", points), "transmitters": ("transmitters.csv", transmitters)})
    assert res.status_code == 201, res.text
    return res.json()


def signed_in(client):
    res = sign_in_form(client, "sub-token", follow_redirects=False)
    assert res.status_code == 303, res.text
    return client


def picture(client, dataset_id: int) -> Image.Image:
    res = client.get(f"/ui/datasets/{dataset_id}/picture.png")
    assert res.status_code == 200 and res.headers["content-type"] == "image/png", res.text
    return Image.open(io.BytesIO(res.content)).convert("RGB")


def pixel(image: Image.Image, width: float, height: float, x: float, y: float) -> tuple[int, int, int]:
    """The colour at map point (x, y) of a titled survey picture of a width x height plan."""
    lay = render.layout(width, height)
    left, top, right, bottom = lay.map
    px = left + x * (right - left) / width
    py = render.TITLE_LINE + bottom - y * (bottom - top) / height
    return image.getpixel((round(px), round(py)))


def test_an_unscored_dataset_shows_its_transmitters_and_points_in_grey(client):
    dataset = upload(client)
    page = signed_in(client).get("/ui/datasets")
    assert page.status_code == 200
    assert f'src="/ui/datasets/{dataset["id"]}/picture.png"' in page.text and "points only" in page.text
    image = picture(client, dataset["id"])
    frame = (10.0, 7.0)  # the survey's frame: 1 m beyond its points' farthest corner (9, 6)
    for _, x, y in TRANSMITTERS:
        assert pixel(image, *frame, x, y) == render.INK, (x, y)
    for x, y, _ in POINTS:
        assert pixel(image, *frame, x, y) == render.POINT, (x, y)
    assert pixel(image, *frame, *EMPTY_AT) == render.BACKGROUND
    assert client.get("/ui/datasets/999/picture.png").status_code == 404


def finish_survey_run(client, dataset: dict, tmp_path, methods=("knn",)) -> tuple[int, dict]:
    """Submit a survey of the dataset (no floor plan: its map is the survey's frame), run it
    with beaconlib as a worker would, and complete the job with its result."""
    spec = {"kind": "survey", "name": "s", "survey": {
        "dataset": dataset["id"], "split": {"by": "group", "train": ["day1"], "test": ["day2"]},
        "methods": list(methods)}}
    assert submit(client, {"spec": spec}).status_code == 201
    job = claim(client).json()
    points, transmitters = csv_pair()
    (tmp_path / "p.csv").write_text(points)
    (tmp_path / "t.csv").write_text(transmitters)
    result = run_survey(parse_spec(job["spec"]), None, survey=read_survey(tmp_path / "p.csv", tmp_path / "t.csv"))
    doc = {"kind": "survey", "spec": job["spec"], "environment": {"versions": {}, "device": "cpu", "seed": 0},
           **result}
    hand_in(client, job, doc)
    return job["run_id"], result["survey"]


def test_a_scored_dataset_colours_its_test_points_by_the_runs_error(client, tmp_path):
    dataset = upload(client)
    run_id, survey = finish_survey_run(client, dataset, tmp_path)
    page = signed_in(client).get("/ui/datasets")
    assert f'href="/ui/runs/{run_id}">run {run_id}</a>' in page.text
    assert client.get(f"/ui/runs/{run_id}").status_code == 200  # the run it links, with its result.json
    image = picture(client, dataset["id"])
    frame = (10.0, 7.0)  # the run's map: the same frame
    errors = np.array(survey["test_points"]["errors"]["knn"])
    top = float(np.quantile(errors, 0.99)) or 1.0
    for (x, y), error in zip(survey["test_points"]["xy"], errors, strict=True):
        expected = tuple(int(c) for c in render._viridis_like(np.array(min(error / top, 1.0))))
        assert pixel(image, *frame, x, y) == expected, (x, y, error)
    trained = [(x, y) for x, y, group in POINTS if group == "day1"]
    assert all(pixel(image, *frame, x, y) == render.POINT for x, y in trained)
    assert all(pixel(image, *frame, x, y) == render.INK for _, x, y in TRANSMITTERS)


def test_a_new_dataset_that_reuses_a_deleted_ones_id_gets_its_own_picture(client):
    first = upload(client, name="first")
    signed_in(client)
    before = client.get(f"/ui/datasets/{first['id']}/picture.png")
    assert before.status_code == 200
    assert client.delete(f"/api/v1/datasets/{first['id']}", headers=ADMIN).status_code in (200, 204)
    second = upload(client, name="second-with-a-longer-name")
    after = client.get(f"/ui/datasets/{second['id']}/picture.png")
    assert after.status_code == 200 and after.headers["content-type"] == "image/png"
    if second["id"] == first["id"]:  # SQLite hands the id on: the cache must not
        assert after.content != before.content  # the title names the new dataset
