"""Survey datasets over the real app (SQLite and PostgreSQL): upload of the generic CSV pair
and of tetam archives, list, get, download, delete, and each refusal naming its field with
nothing stored."""

from __future__ import annotations

import gzip
import hashlib
import io
import tarfile
import zipfile
from datetime import UTC, datetime
from pathlib import Path
from typing import get_args

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import select

from beaconlib import ExperimentSpec, ReadLimits, read_survey, read_tetam, write_survey
from service import queries
from service.app import collect_artifacts
from service.models import DatasetRecord, Experiment, Run
from tests.service.conftest import make_client
from tests.service.helpers import ADMIN, SMOKE, SUBMIT, WORKER, claim, submit

TETAM = Path(__file__).resolve().parents[2] / "data" / "tetam"
TRANSMITTERS = "id,x,y,z\nap1,0,0,2.5\nap2,10,0,2.5\nap3,5,8,3\n"
POINTS = "x,y,group,ap1,ap2,ap3\n1,1,day1,-40,-70,\n9,1,day1,-72,-41,100\n5,6,day2,NaN,-65,-38\n"
SURVEY_KIND = "survey" in get_args(ExperimentSpec.model_fields["kind"].annotation)


def upload(client, name="office", points=POINTS, transmitters=TRANSMITTERS, **params):
    files = {}
    if points is not None:
        files["points"] = ("points.csv", points)
    if transmitters is not None:
        files["transmitters"] = ("transmitters.csv", transmitters)
    return client.post("/api/v1/datasets", params={"name": name, **params}, files=files, headers=SUBMIT)


def upload_archive(client, data: bytes, name="tetam", filename="tetam.tar.gz"):
    return client.post("/api/v1/datasets", params={"name": name, "format": "tetam"},
                       files={"archive": (filename, data)}, headers=SUBMIT)


def tar_of(root: Path, prefix: str = "") -> bytes:
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        for path in sorted(root.rglob("*")):
            tar.add(path, arcname=prefix + path.relative_to(root).as_posix(), recursive=False)
    return buffer.getvalue()


def zip_of(root: Path) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        for path in sorted(root.rglob("*")):
            zf.write(path, path.relative_to(root).as_posix())
    return buffer.getvalue()


def stored_nothing(client) -> bool:
    listed = client.get("/api/v1/datasets", headers=SUBMIT).json()
    files = [p for p in Path(client.app.state.settings.artifact_dir).rglob("*") if p.is_file()]
    return listed["total"] == 0 and files == []


def same_survey(a, b) -> bool:
    return (a.transmitters == b.transmitters and np.array_equal(a.transmitter_xy, b.transmitter_xy)
            and np.array_equal(a.xy, b.xy) and a.group.tolist() == b.group.tolist()
            and np.array_equal(a.rssi, b.rssi, equal_nan=True))


def test_upload_list_get_download_round_trip(client, tmp_path):
    created = upload(client)
    assert created.status_code == 201, created.text
    body = created.json()
    assert {k: body[k] for k in ("name", "format", "transmitters", "points", "num_groups", "dropped_readings",
                                 "has_floors", "bounding_box", "groups")} == {
        "name": "office", "format": "csv", "transmitters": 3, "points": 3, "num_groups": 2, "dropped_readings": 0,
        "has_floors": False, "bounding_box": [1.0, 1.0, 9.0, 6.0], "groups": ["day1", "day2"]}
    assert body["heard_fraction"] == pytest.approx(6 / 9)
    listed = client.get("/api/v1/datasets", headers=SUBMIT).json()
    assert listed["total"] == 1 and listed["next_offset"] is None and "groups" not in listed["items"][0]
    assert client.get(f"/api/v1/datasets/{body['id']}", headers=SUBMIT).json() == body
    assert client.get("/api/v1/datasets/office", headers=SUBMIT).json() == body
    # the files come back as the generic pair: the same survey as the one uploaded
    (tmp_path / "p.csv").write_text(POINTS)
    (tmp_path / "t.csv").write_text(TRANSMITTERS)
    for name in ("points", "transmitters"):
        res = client.get(f"/api/v1/datasets/office/files/{name}", headers=SUBMIT)
        assert res.status_code == 200 and res.headers["content-type"].startswith("text/csv")
        assert res.headers["x-checksum-sha256"] == hashlib.sha256(res.content).hexdigest()
        assert {"name": name, "sha256": res.headers["x-checksum-sha256"], "size": len(res.content)} in body["files"]
        (tmp_path / f"down-{name}.csv").write_bytes(res.content)
    down = read_survey(tmp_path / "down-points.csv", tmp_path / "down-transmitters.csv")
    assert same_survey(down, read_survey(tmp_path / "p.csv", tmp_path / "t.csv"))
    assert client.get("/api/v1/datasets/office/files/readme", headers=SUBMIT).status_code == 422
    assert client.get("/api/v1/datasets/nowhere", headers=SUBMIT).status_code == 404
    assert client.get("/api/v1/datasets", headers=WORKER).status_code == 403  # reads need a submit token


def test_uji_style_columns_are_named_in_the_query(client):
    points = "WAP1,WAP2,LONGITUDE,LATITUDE,FLOOR,USERID\n-80,100,-7541.2,4864921.9,2,11\n100,-55,-7539,4864925,1,11\n"
    res = upload(client, "uji", points=points, transmitters="id,x,y\nWAP1,0,0\nWAP2,3,4\n",
                 column=["x:LONGITUDE", "y:LATITUDE", "floor:FLOOR"], ignore=["USERID"])
    assert res.status_code == 201, res.text
    # no group column: one group, named after the uploaded file (as read_survey names it)
    assert res.json()["has_floors"] and res.json()["groups"] == ["points"] and res.json()["points"] == 2


BAD_CSV = [
    ({"points": "x,y,ap1\n1,1,-40\n2,inf,-50\n"}, ["body", "points"],
     "points.csv line 3, column 'y': must be a finite number, got 'inf'"),
    ({"points": "x,y,ap1\n1,1,-140\n"}, ["body", "points"], "points.csv line 2, column 'ap1': RSSI -140 dBm outside"),
    ({"points": "x,y,ap9\n1,1,-40\n"}, ["body", "points"],
     "points.csv line 1, column 'ap9': names no transmitter of transmitters.csv"),
    ({"points": "x,y,ap1\n1,1\n"}, ["body", "points"], "points.csv line 2, column 'ap1': 2 values for 3 columns"),
    ({"transmitters": "id,x,y\nap1,0,0\nap1,1,1\n"}, ["body", "transmitters"],
     "transmitters.csv line 3, column 'id': transmitter 'ap1' listed twice"),
    ({"transmitters": "id,x\nap1,0\n"}, ["body", "transmitters"], "transmitters.csv line 1, column 'y'"),
    ({"transmitters": "id,x,y\nx,0,0\n", "points": "x,y\n1,1\n"}, ["body", "transmitters"],
     "transmitter id(s) ['x'] are names of the points file's own columns"),
    ({"points": b"x,y,ap1\n1,1,-4\xff0\n"}, ["body", "points"], "not UTF-8 text"),
    ({"points": "x,y,ap1\n1,1,-40\x00\n"}, ["body", "points"], "NUL"),
    ({"points": 'x,y,ap1\n1,1,"' + "9" * 200_000 + '"\n'}, ["body", "points"], "field larger than field limit"),
    ({"points": None}, ["body", "points"], "required for format 'csv'"),
    ({"transmitters": None}, ["body", "transmitters"], "required for format 'csv'"),
]


@pytest.mark.parametrize("given, loc, needle", BAD_CSV)
def test_a_bad_csv_is_a_422_at_its_field_and_nothing_is_stored(client, given, loc, needle):
    files = {"points": "x,y,ap1\n1,1,-40\n", "transmitters": "id,x,y\nap1,0,0\n", **given}
    res = upload(client, **files)
    assert res.status_code == 422, res.text
    [error] = res.json()["detail"]
    assert error["loc"] == loc and needle in error["msg"] and "\n" not in error["msg"], error
    assert "/tmp" not in error["msg"] and "beacon-dataset-" not in error["msg"]  # no server path shown
    assert stored_nothing(client)


NEAR_CSV = st.sampled_from(list(",\n\r\"x-.0123456789eEnaNif\x00 \u9577"))


def _mutated(text: str):
    """``text`` with a few characters cut and a few inserted somewhere."""
    return st.tuples(st.integers(0, len(text)), st.integers(0, 5), st.text(NEAR_CSV, max_size=6)).map(
        lambda t: text[:t[0]] + t[2] + text[t[0] + t[1]:])


def test_a_damaged_csv_is_stored_whole_or_refused_at_its_field(client):
    """Random damage to a valid pair: a 201 (and the survey the reader makes of it), or a 422
    naming points or transmitters with nothing stored; never a 5xx."""

    @given(points=_mutated("x,y,z,floor,group,ap1,ap2\n1,1,0,1,day1,-40,-70\n9,1,0,2,day1,-72,100\n"),
           transmitters=_mutated("id,x,y,z,floor\nap1,0,0,2.5,1\nap2,10,0,2.5,2\n"))
    @settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    def check(points, transmitters):
        res = upload(client, "damaged", points=points, transmitters=transmitters)
        assert res.status_code in (201, 422), res.text
        if res.status_code == 422:
            assert res.json()["detail"][0]["loc"] in (["body", "points"], ["body", "transmitters"])
            assert client.get("/api/v1/datasets", headers=SUBMIT).json()["total"] == 0
        else:
            assert client.delete("/api/v1/datasets/damaged", headers=SUBMIT).status_code == 204

    check()


@pytest.mark.parametrize("params, loc", [
    ({"name": "123"}, ["query", "name"]),  # all digits would read as an id
    ({"name": "a/b"}, ["query", "name"]),
    ({"format": "xlsx"}, ["query", "format"]),
    ({"column": "height:H"}, ["query", "column", 0]),
    ({"column": ["x:A", "x:B"]}, ["query", "column"]),
])
def test_bad_parameters_are_a_422_naming_them(client, params, loc):
    res = upload(client, **params)
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == loc, res.text
    assert stored_nothing(client)


def test_a_file_of_the_other_format_is_refused(client):
    res = client.post("/api/v1/datasets", params={"name": "mixed"}, headers=SUBMIT,
                      files={"points": ("p.csv", POINTS), "transmitters": ("t.csv", TRANSMITTERS),
                             "archive": ("a.zip", b"PK")})
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "archive"]
    res = client.post("/api/v1/datasets", params={"name": "mixed", "format": "tetam"}, headers=SUBMIT,
                      files={"points": ("p.csv", POINTS)})
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "points"]
    assert stored_nothing(client)


def test_a_file_over_its_cap_is_a_413_and_so_is_a_body_over_the_artifact_limit(client, migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path / "tight", limits=ReadLimits(survey_bytes=len(POINTS) - 1)) as tight:
        res = upload(tight)
        [error] = res.json()["detail"]
        assert res.status_code == 413 and error["loc"] == ["body", "points"], res.text
        assert error["ctx"] == {"limit": "survey_bytes"}
        assert stored_nothing(tight)
    # an upload's body is capped by BEACON_MAX_ARTIFACT_BYTES, not the general body limit
    with make_client(migrated_url, tmp_path / "small", max_artifact_bytes=200) as small:
        assert upload(small).status_code == 413
        assert stored_nothing(small)
    with make_client(migrated_url, tmp_path / "large", max_body_bytes=200) as large:
        assert upload(large, "large").status_code == 201


def test_a_taken_name_is_a_409_and_the_first_dataset_stays(client):
    first = upload(client).json()
    res = upload(client, points="x,y,ap1\n0,0,-50\n", transmitters="id,x,y\nap1,0,0\n")
    assert res.status_code == 409
    assert client.get("/api/v1/datasets/office", headers=SUBMIT).json() == first


@pytest.mark.parametrize("pack", [tar_of, zip_of, lambda root: tar_of(root, prefix="ble-rssi-tetam/")],
                         ids=["tar.gz", "zip", "tar.gz with a top folder"])
def test_a_tetam_archive_is_stored_as_the_generic_pair(client, tmp_path, pack):
    res = upload_archive(client, pack(TETAM))
    assert res.status_code == 201, res.text
    expected = read_tetam(TETAM, sets=("set_1",))
    body = res.json()
    assert body["format"] == "tetam" and body["points"] == len(expected) and body["transmitters"] == 12
    assert body["groups"] == expected.groups and body["dropped_readings"] == expected.dropped
    for name in ("points", "transmitters"):
        (tmp_path / f"{name}.csv").write_bytes(client.get(f"/api/v1/datasets/tetam/files/{name}",
                                                          headers=SUBMIT).content)
    assert same_survey(read_survey(tmp_path / "points.csv", tmp_path / "transmitters.csv"), expected)
    write_survey(expected, tmp_path / "p.csv", tmp_path / "t.csv")  # the normalised form, byte for byte
    assert (tmp_path / "points.csv").read_bytes() == (tmp_path / "p.csv").read_bytes()


def _tar(*members: tarfile.TarInfo, data: bytes = b"x") -> bytes:
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as tar:
        for member in members:
            tar.addfile(member, io.BytesIO(data) if member.isreg() else None)
    # mtime=0: the same bytes on every collection (pytest-xdist workers must agree on test ids)
    return gzip.compress(buffer.getvalue(), mtime=0)


def _member(name: str, kind=tarfile.REGTYPE, link: str = "", size: int = 1) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type, info.linkname, info.size = kind, link, size if kind == tarfile.REGTYPE else 0
    return info


def _zip_symlink() -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        info = zipfile.ZipInfo("cnf/tetam.dev")
        info.external_attr = (0o120777 << 16)  # a symbolic link
        zf.writestr(info, "/etc/passwd")
    return buffer.getvalue()


@pytest.mark.parametrize("archive, needle", [
    (_tar(_member("../evil")), "'..' are not allowed"),
    (_tar(_member("/tmp/evil")), "absolute paths"),
    (_tar(_member("cnf/tetam.dev", tarfile.SYMTYPE, "/etc/passwd")), "links and special files"),
    (_tar(_member("cnf/tetam.dev", tarfile.LNKTYPE, "x")), "links and special files"),
    (_zip_symlink(), "links and special files"),
    (_tar(_member("notes.txt")), "no cnf/tetam.dev"),
    (b"not an archive at all", "not a .zip, .tar.gz or .tar archive"),
    (_tar(_member("cnf/tetam.dev", size=7), _member("hst/set_1", tarfile.DIRTYPE), data=b"Other:1"),
     "cnf/tetam.dev: no 'Dongles:' line"),
    (_tar(_member("cnf/tetam.dev", size=7), data=b"Other:1"), "no fingerprint sets"),
])
def test_an_unsafe_or_wrong_archive_is_a_422_and_nothing_is_stored(client, archive, needle):
    res = upload_archive(client, archive)
    assert res.status_code == 422, res.text
    [error] = res.json()["detail"]
    assert error["loc"] == ["body", "archive"] and needle in error["msg"], error
    assert stored_nothing(client)


def test_an_archive_that_unpacks_past_the_cap_is_a_413(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path, limits=ReadLimits(archive_bytes=1000)) as client:
        res = upload_archive(client, tar_of(TETAM))
        assert res.status_code == 413 and "unpacked" in res.json()["detail"][0]["msg"], res.text
        assert stored_nothing(client)


def _survey_run(client, dataset_id: int | str) -> int:
    """A run whose stored spec names the dataset, written as submit stores one."""
    with client.app.state.db.session() as session:
        experiment = Experiment(name="s", submitted={}, spec={}, priority=0, body_sha256="x",
                                created_at=datetime.now(UTC))
        session.add(experiment)
        session.flush()
        run = Run(experiment_id=experiment.id, map_id=1, sweep_point={}, kind="survey", method="knn",
                  propagation="standard", channels=1, created_at=datetime.now(UTC),
                  spec={"kind": "survey", "survey": {"dataset": dataset_id}})
        session.add(run)
        session.flush()
        return run.id


def test_delete_an_unused_dataset_and_not_a_used_one(client):
    used = upload(client, "used").json()
    unused = upload(client, "unused").json()
    _survey_run(client, used["id"])
    _survey_run(client, "data/office")  # a path, as no submit stores one: no error, no match
    assert client.delete("/api/v1/datasets/used", headers=SUBMIT).status_code == 409
    assert client.delete(f"/api/v1/datasets/{used['id']}", headers=SUBMIT).status_code == 409
    assert client.get("/api/v1/datasets/used", headers=SUBMIT).status_code == 200
    assert client.delete("/api/v1/datasets/unused", headers=WORKER).status_code == 403
    assert client.delete(f"/api/v1/datasets/{unused['id']}", headers=SUBMIT).status_code == 204
    assert client.get("/api/v1/datasets/unused", headers=SUBMIT).status_code == 404
    assert client.delete("/api/v1/datasets/unused", headers=SUBMIT).status_code == 404
    assert upload(client, "unused").status_code == 201  # the name is free again


def test_the_artifact_collector_keeps_a_datasets_files(client):
    upload(client)
    with client.app.state.db.session() as session:
        [row] = session.scalars(select(DatasetRecord)).all()
        assert queries.artifacts.referenced_digests(session) >= {row.points_sha256, row.transmitters_sha256}
    assert collect_artifacts(client.app.state.db, client.app.state.store, grace_seconds=0) == 0
    for name in ("points", "transmitters"):
        assert client.get(f"/api/v1/datasets/office/files/{name}", headers=SUBMIT).status_code == 200


def test_a_worker_downloads_the_dataset_of_the_job_it_holds(client):
    dataset = upload(client).json()
    other = upload(client, "other").json()
    assert submit(client, {"spec": SMOKE}).status_code == 201
    job = claim(client).json()
    with client.app.state.db.session() as session:  # the run as a survey spec would store it
        run = session.get(Run, job["run_id"])
        run.spec = {**run.spec, "kind": "survey", "survey": {"dataset": dataset["id"]}}
    held = {**WORKER, "X-Lease-Token": job["lease_token"]}
    path = f"/api/v1/worker/jobs/{job['job_id']}/datasets/{dataset['id']}/files"
    res = client.get(f"{path}/points", headers=held)
    public = client.get("/api/v1/datasets/office/files/points", headers=SUBMIT)
    assert res.status_code == 200 and res.content == public.content
    assert res.headers["x-checksum-sha256"] == hashlib.sha256(res.content).hexdigest()
    assert client.get(f"{path}/transmitters", headers=held).status_code == 200
    assert client.get(f"{path}/points", headers={**WORKER, "X-Lease-Token": "stale"}).status_code == 409
    assert client.get(f"{path}/points", headers={**SUBMIT, "X-Lease-Token": job["lease_token"]}).status_code == 403
    elsewhere = f"/api/v1/worker/jobs/{job['job_id']}/datasets/{other['id']}/files/points"
    assert client.get(elsewhere, headers=held).status_code == 404  # not the job's dataset
    assert client.get(f"{path}/points", headers=ADMIN | {"X-Lease-Token": job["lease_token"]}).status_code == 200


SPLIT = {"by": "group", "train": ["day1"], "test": ["day2"]}


def survey_spec(dataset, **section) -> dict:
    return {"spec": {"kind": "survey", "preset": "smoke", "name": "s", "map": "map1",
                     "survey": {"dataset": dataset, "split": SPLIT, "methods": ["knn"], **section}}}


@pytest.mark.skipif(not SURVEY_KIND, reason="the survey spec kind has not landed in beaconlib.specs yet")
def test_a_survey_spec_names_a_stored_dataset_by_name_or_id_kept_as_its_id(client):
    dataset = upload(client).json()
    for ref in ("office", dataset["id"], str(dataset["id"])):
        res = submit(client, survey_spec(ref))
        assert res.status_code == 201, res.text
        run = client.get(f"/api/v1/runs/{res.json()['runs'][0]['id']}", headers=SUBMIT).json()
        assert run["spec"]["survey"]["dataset"] == dataset["id"]
        job = claim(client).json()  # what a worker is given
        assert job["spec"]["survey"]["dataset"] == dataset["id"]
    assert client.delete("/api/v1/datasets/office", headers=SUBMIT).status_code == 409


@pytest.mark.skipif(not SURVEY_KIND, reason="the survey spec kind has not landed in beaconlib.specs yet")
@pytest.mark.parametrize("body, loc", [
    (survey_spec("surveys/office"), ["body", "spec", "survey", "dataset"]),
    (survey_spec(999), ["body", "spec", "survey", "dataset"]),
    (survey_spec("office", window=2.0, format="tetam"), ["body", "spec", "survey", "window"]),
    (survey_spec("office", split={"by": "group", "train": ["day1"], "test": ["day9"]}),
     ["body", "spec", "survey", "split", "test"]),
    (survey_spec("office", keep={"k_min": 2, "k_max": 4}), ["body", "spec", "survey", "keep", "k_max"]),
    (survey_spec("office", keep={"k_min": 4}), ["body", "spec", "survey", "keep", "k_min"]),
    ({**survey_spec("office"), "sweep": {"survey.dataset": ["office", "nowhere"]}},
     ["body", "sweep", "survey", "dataset"]),
])
def test_a_survey_spec_without_a_usable_stored_dataset_is_a_422_and_queues_nothing(client, body, loc):
    upload(client)
    res = submit(client, body)
    assert res.status_code == 422 and res.json()["detail"][0]["loc"][:len(loc)] == loc, res.text
    assert client.get("/api/v1/experiments", headers=SUBMIT).json()["total"] == 0


def fitted_spec(dataset, **fit) -> dict:
    return {"spec": {**SMOKE, "placement": {"kind": "fixed", "layout": "grid", "count": 4},
                     "propagation": {"fit": {"dataset": dataset, **fit}}}}


def test_a_fitted_propagation_names_a_stored_dataset_kept_as_its_id(client):
    dataset = upload(client).json()
    res = submit(client, fitted_spec("office"))
    assert res.status_code == 201, res.text
    run = client.get(f"/api/v1/runs/{res.json()['runs'][0]['id']}", headers=SUBMIT).json()
    assert run["spec"]["propagation"]["fit"]["dataset"] == dataset["id"]
    job = claim(client).json()  # the worker holding the job may download the dataset, and no other
    for name in ("points", "transmitters"):
        got = client.get(f"/api/v1/worker/jobs/{job['job_id']}/datasets/{dataset['id']}/files/{name}",
                         headers={**WORKER, "X-Lease-Token": job["lease_token"]})
        assert got.status_code == 200, got.text
    assert client.get(f"/api/v1/worker/jobs/{job['job_id']}/datasets/{dataset['id']}/files/points",
                      headers={**WORKER, "X-Lease-Token": "forged"}).status_code == 409
    assert client.delete("/api/v1/datasets/office", headers=SUBMIT).status_code == 409  # used by the run


@pytest.mark.parametrize("body, loc", [
    (fitted_spec("nowhere"), ["body", "spec", "propagation", "fit", "dataset"]),
    (fitted_spec("office", window=2.0), ["body", "spec", "propagation", "fit", "window"]),
    (fitted_spec("office", groups=["day9"]), ["body", "spec", "propagation", "fit", "groups"]),
])
def test_a_fitted_propagation_without_a_usable_stored_dataset_is_a_422(client, body, loc):
    upload(client)
    res = submit(client, body)
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == loc, res.text
    assert client.get("/api/v1/experiments", headers=SUBMIT).json()["total"] == 0
