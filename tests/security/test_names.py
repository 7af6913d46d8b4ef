"""Finding 6 of the uploads review: a name regex that ``re.match``\\es with ``$`` accepts a
name ending in a newline (``$`` also matches before a final ``\\n``), so
``result.json%0A`` or ``checkpoint.pt%0A`` was stored, listed and served to anonymous
readers as a file other than the private one. Every regex that guards a name fullmatches."""

from __future__ import annotations

import hashlib

import pytest

from service.artifacts import validate_name
from service.errors import ArtifactError
from service.settings import Settings
from tests.security.helpers import claim, submit, upload
from tests.service.helpers import ADMIN, SUBMIT


@pytest.mark.parametrize("name", ["result.json\n", "checkpoint.pt\n", "traceback.txt\n"])
def test_an_artifact_name_ending_in_a_newline_is_refused(client, name):
    submit(client)
    job = claim(client, worker_id="w")
    res = upload(client, job, name.replace("\n", "%0A"), b"{}")
    assert res.status_code == 422, res.text
    assert res.json()["detail"][0]["loc"] == ["path", "name"]
    listed = client.get(f"/api/v1/runs/{job['run_id']}/artifacts", headers=ADMIN).json()
    assert listed == []


@pytest.mark.parametrize("name", ["a\n", "a\r", "a\x00", "\na", "a.b\n"])
def test_validate_name_fullmatches(name):
    with pytest.raises(ArtifactError):
        validate_name(name)


def test_a_token_digest_ending_in_a_newline_is_a_token_not_a_digest():
    digest = "sha256:" + "0" * 64
    settings = Settings(tokens={digest: ["submit"], digest + "\n": ["worker"]})
    assert set(settings.token_hashes()) == {"0" * 64, hashlib.sha256((digest + "\n").encode()).hexdigest()}


@pytest.mark.parametrize("name", ["map\n", "m%0A"])
def test_map_and_dataset_names_ending_in_a_newline_are_refused(client, name):
    name = name.replace("%0A", "\n")
    res = client.post("/api/v1/maps/upload", params={"name": name, "format": "nbp"},
                      files={"file": ("m.txt", b"1000 1000\n2 2\n")}, headers=SUBMIT)
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["query", "name"], res.text
    res = client.post("/api/v1/datasets", params={"name": name, "format": "csv"},
                      files={"points": ("p.csv", b"x,y\n1,1\n"), "transmitters": ("t.csv", b"id,x,y\na,0,0\n")},
                      headers=SUBMIT)
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["query", "name"], res.text
    res = client.post("/api/v1/maps", json={"name": name, "width": 1, "height": 1, "walls": [],
                                            "sites": {"nx": 1, "ny": 1}}, headers=SUBMIT)
    assert res.status_code == 422 and res.json()["detail"][0]["loc"] == ["body", "name"], res.text


def test_a_fingerprint_file_name_ending_in_a_newline_is_not_a_fingerprint():
    from beaconlib.survey.tetam import FINGERPRINT

    assert FINGERPRINT.fullmatch("sensor1_0.1_0.2_1.85.mbd.gz")
    assert not FINGERPRINT.fullmatch("sensor1_0.1_0.2_1.85.mbd.gz\n")
