"""Survey runs through the service without a floor plan (issue 26, finding 6): as locally,
with a frame over the stored dataset's extent as the run's map (walls none; only drawings
use it), one per dataset, from the origin; a random split that cannot leave a test part is
a 422 at the split, and queues nothing."""

from __future__ import annotations

from tests.service.helpers import SUBMIT, WORKER, claim, submit

TRANSMITTERS = "id,x,y\nap1,0,0\nap2,10,0\nap3,5,8\n"
POINTS = "x,y,group,ap1,ap2,ap3\n1,1,day1,-40,-70,-60\n9,1,day1,-72,-41,-66\n5,6,day2,-61,-65,-38\n"


def upload(client, name="office", points=POINTS, transmitters=TRANSMITTERS):
    files = {"points": ("points.csv", points), "transmitters": ("transmitters.csv", transmitters)}
    res = client.post("/api/v1/datasets", params={"name": name}, files=files, headers=SUBMIT)
    assert res.status_code == 201, res.text
    return res.json()


def unplanned(dataset, **survey) -> dict:
    return {"spec": {"kind": "survey", "name": "s", "survey": {
        "dataset": dataset, "split": {"by": "group", "train": ["day1"], "test": ["day2"]}, "methods": ["knn"],
        **survey}}}


def queued(client) -> int:
    return client.get("/api/v1/experiments", headers=SUBMIT).json()["total"]


def test_a_survey_without_a_floor_plan_runs_on_a_frame_of_its_extent(client):
    dataset = upload(client)
    first, second = submit(client, unplanned("office")), submit(client, unplanned(dataset["id"]))
    assert first.status_code == 201 and second.status_code == 201, (first.text, second.text)
    runs = [client.get(f"/api/v1/runs/{r.json()['runs'][0]['id']}", headers=SUBMIT).json() for r in (first, second)]
    assert runs[0]["map"] == runs[1]["map"] == f"survey-frame:{dataset['id']}"  # one frame per dataset
    assert runs[0]["spec"]["map"] == "none"
    job = claim(client).json()
    frame = client.get(f"/api/v1/worker/maps/{job['map_id']}", headers=WORKER).json()["map"]
    assert (frame["width"], frame["height"]) == (10.0, 7.0)  # 1 m beyond the points' (9, 6)
    assert frame["walls"] == []


def test_a_survey_partly_at_negative_coordinates_runs_on_a_frame_from_the_origin(client):
    upload(client, points=POINTS.replace("\n1,1,", "\n-3,-1,"))
    res = submit(client, unplanned("office"))
    assert res.status_code == 201, res.text
    frame = client.get(f"/api/v1/maps/{res.json()['runs'][0]['map']}", headers=SUBMIT)
    assert frame.status_code == 200 and (frame.json()["width"], frame.json()["height"]) == (10.0, 7.0)


def test_a_random_split_with_no_room_for_a_test_part_is_a_422_at_the_split(client):
    upload(client, points="x,y,group,ap1,ap2,ap3\n1,1,day1,-40,-70,-60\n1,1,day1,-41,-71,-61\n")
    res = submit(client, unplanned("office", split={"by": "random", "test_fraction": 0.01}))
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "spec", "survey", "split"], res.text
    assert queued(client) == 0
    upload(client, name="wide")  # three positions: a random split holds one out, however small test_fraction
    assert submit(client, unplanned("wide", split={"by": "random", "test_fraction": 0.01})).status_code == 201
