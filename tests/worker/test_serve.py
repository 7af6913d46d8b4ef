"""QueueWorker against a real HTTP server speaking the worker protocol (tests/worker/fake_service.py),
for what the real service cannot be made to do on demand: refuse one upload, serve a crafted
checkpoint, cancel at a given moment."""

from __future__ import annotations

import hashlib
import json
import logging
import threading
import time
from contextlib import contextmanager

import pytest
import torch

from beaconlib import protocol
from beaconlib.specs import parse_spec
from tests.grouping import require_exact_batching
from tests.worker.fake_service import FakeService, serving
from tests.worker.helpers import Exploit
from worker.client import ServiceClient
from worker.runner import run_spec
from worker.serve import QueueWorker

TRAIN = {"name": "train", "preset": "smoke", "placement": {"kind": "fixed", "layout": "grid", "count": 12},
         "training": {"iterations": 40, "checkpoint_every": 20, "log_every": 10}}


# more trials (600, one callback) than the smoke preset's 300 training iterations
SELECTION = {"name": "select", "kind": "beacon-selection", "preset": "smoke", "selection": {"trials": 600, "c_max": 5}}


NETWORK = {"name": "net", "kind": "network-localization", "preset": "smoke"}


# a kNN database build of about two minutes on two cores, with no training callback in it
LONG_BUILD = {"name": "build", "preset": "smoke", "placement": {"kind": "fixed", "layout": "nbp:beacon9"},
              "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.002, "fingerprint_draws": 4}}}


@contextmanager
def fake_service(retry_seconds: float = 1.0):
    service = FakeService()
    with serving(service.app) as url:
        client = ServiceClient(url, "wrk-token", retry_seconds=retry_seconds)
        try:
            yield service, client
        finally:
            client.close()


def make_worker(client, tmp_path) -> QueueWorker:
    return QueueWorker(client, worker_id="w-test", capabilities=[], work_dir=tmp_path / "work", poll_seconds=0.2,
                       heartbeat_seconds=0.2, grace_seconds=0)


@contextmanager
def serving_in_thread(worker: QueueWorker):
    served: list[int] = []
    thread = threading.Thread(target=lambda: served.append(worker.serve()), daemon=True)
    thread.start()
    try:
        yield served
    finally:
        worker.draining.set()
        thread.join(60)
        assert not thread.is_alive()


@pytest.fixture(scope="module")
def valid_checkpoint(tmp_path_factory) -> bytes:
    out = tmp_path_factory.mktemp("pre")
    run_spec(parse_spec(TRAIN), out)  # leaves its last checkpoint, at iteration 20
    return (out / protocol.CHECKPOINT_FILE).read_bytes()


@pytest.mark.parametrize("case", ["malicious", "checksum mismatch", "planted", "valid"])
def test_a_checkpoint_that_cannot_be_trusted_is_not_loaded_and_the_job_runs_from_scratch(
        tmp_path, caplog, valid_checkpoint, case):
    marker = tmp_path / "pwned"
    if case == "malicious":
        torch.save(Exploit(marker), tmp_path / "evil.pt")
        job_kwargs = {"checkpoint": (tmp_path / "evil.pt").read_bytes()}  # with its true digest
    elif case == "checksum mismatch":
        job_kwargs = {"checkpoint": valid_checkpoint, "checkpoint_sha256": hashlib.sha256(b"other").hexdigest()}
    elif case == "planted":  # loads weights-only and matches its digest, but is no state of this spec
        torch.save({"format": 1, "trainer": {"iteration": "x"}, "snapshots": []}, tmp_path / "planted.pt")
        job_kwargs = {"checkpoint": (tmp_path / "planted.pt").read_bytes()}
    else:
        job_kwargs = {"checkpoint": valid_checkpoint}
    caplog.set_level(logging.WARNING, logger="beacon.worker")
    with fake_service() as (service, client):
        job = service.add_job(TRAIN, **job_kwargs)
        assert make_worker(client, tmp_path).serve(once=True) == 1
    assert job.state == "succeeded" and not marker.exists()
    assert all(h["status"] == 200 for h in job.heartbeats)
    # the live points are progress only (the result's history is the record): whichever came
    # in, a resumed run trains from iteration 20, past the checkpoint a fresh one writes there
    checkpoints = len(service.statuses(f"upload:{protocol.CHECKPOINT_FILE}"))
    assert checkpoints == (0 if case == "valid" else 1)
    if case == "valid":  # the control: a good checkpoint is resumed from iteration 20
        assert set(job.history("mse")) <= {30, 40}
        assert "starting from scratch" not in caplog.text
        # and the result says which checkpoint it came from
        assert job.result["environment"]["resumed_from_checkpoint"] == hashlib.sha256(valid_checkpoint).hexdigest()
    else:
        assert set(job.history("mse")) <= {10, 20, 30, 40}
        assert "starting from scratch" in caplog.text
        assert {"malicious": "weights-only", "checksum mismatch": "does not match",
                "planted": "could not be resumed"}[case] in caplog.text
        assert "resumed_from_checkpoint" not in job.result["environment"]
    assert job.result["history"]["iteration"] == [10, 20, 30, 40]
    # the result travels once: in the completion, which the service keeps as result.json
    assert f"upload:{protocol.RESULT_FILE}" not in {what for what, _, _ in service.calls}
    assert json.loads(job.artifacts[protocol.RESULT_FILE]) == job.result


@pytest.mark.parametrize("faults", [
    {"upload:recording.rrd": 500},
    {"heartbeat": 503},  # the lease cannot be renewed before the hand-in
    {"complete": 500},
    {"complete": 422},
    {"complete": 500, "fail": 500},  # not even the failure can be reported: left to its lease
])
@pytest.mark.slow  # trains or runs for over 1.5 s alone: out of make check (docs/testing.md)
def test_a_failed_hand_in_fails_that_job_and_serving_goes_on(tmp_path, faults):
    with fake_service() as (service, client):
        broken = service.add_job(SELECTION, faults=faults)
        fine = service.add_job(SELECTION)
        worker = make_worker(client, tmp_path)
        with serving_in_thread(worker) as served:
            assert fine.ended.wait(120), service.calls
        assert served == [2]
    assert fine.state == "succeeded"
    if "fail" in faults:
        assert broken.state == "running" and broken.failure is None
    else:
        # spent retries may pass on another attempt; a refusal (4xx) would come again
        assert broken.state == "failed" and broken.failure["retryable"] is (faults.get("complete") != 422)
        assert broken.failure["error"].startswith("could not hand in the result: ")
        assert "Traceback" in broken.failure["traceback"]


@pytest.mark.parametrize("spec", [SELECTION, NETWORK], ids=["beacon-selection", "network-localization"])
def test_progress_of_a_job_that_does_not_train_stays_within_bounds(tmp_path, spec):
    with fake_service() as (service, client):
        job = service.add_job(spec)
        assert make_worker(client, tmp_path).serve(once=True) == 1
    assert job.state == "succeeded"
    assert job.heartbeats and all(h["status"] == 200 for h in job.heartbeats)  # the lease was renewed
    progress = [h["progress"] for h in job.heartbeats]
    if spec is SELECTION:  # 600 of 600 trials: 1.0, not 600 / 300 training iterations
        assert progress[-1] == 1.0
    else:  # nothing counts up to a known total: no fraction is made up
        assert progress == [None] * len(progress)


@pytest.mark.parametrize("how", ["cancel", "drain"])
def test_cancel_and_drain_stop_a_long_build_within_seconds(tmp_path, how):
    with fake_service() as (service, client):
        job = service.add_job(LONG_BUILD, cancel_requested=how == "cancel")
        worker = make_worker(client, tmp_path)
        with serving_in_thread(worker):
            assert job.beating.wait(60)  # claimed, building
            # CPU time of this process (the worker's thread builds in it): a busy machine slows
            # the wall clock, not the work done between the request and the stop
            asked = time.process_time()
            if how == "drain":  # what the SIGTERM handler does
                worker.draining.set()
            assert job.ended.wait(600)
            took = time.process_time() - asked
    assert took < 10, f"{took:.1f} CPU-s after the request"  # the build alone is about two CPU-minutes
    assert protocol.CHECKPOINT_FILE not in job.artifacts  # no training state yet: nothing to resume
    if how == "cancel":
        assert job.state == "failed" and job.failure == {"worker_id": "w-test", "error": "cancelled on request",
                                                         "retryable": False}
    else:
        assert job.state == "released"


# long enough that a cancel or a drain sent after a few metric points lands mid-training
GROUPED = {"name": "grouped", "preset": "smoke", "placement": {"kind": "learned"},
           "training": {"iterations": 1000, "log_every": 10, "checkpoint_every": 200}}


@pytest.mark.slow  # four learned runs with their evaluations
def test_a_group_settles_each_member_on_its_own(tmp_path):
    """A failing member (a regulariser that leaves no beacon) and a cancelled one leave the
    group; the cancelled one is told to the service as it leaves, the others succeed."""
    require_exact_batching()
    with fake_service() as (service, client):
        jobs = [service.add_job({**GROUPED, "placement": {"kind": "learned", "regularizer": {"lambda0": lam}}})
                for lam in (0.2, 1000.0, 0.5)]
        jobs.append(service.add_job({**GROUPED, "seed": 7}))
        ended_at: dict[int, float] = {}

        def watch(job):
            job.ended.wait(300)
            ended_at[job.job_id] = time.monotonic()

        def cancel_midway():
            while len(jobs[3].history("mse")) < 5:
                time.sleep(0.02)
            jobs[3].cancel_requested = True

        for thread in [threading.Thread(target=watch, args=(j,), daemon=True) for j in jobs] + [
                threading.Thread(target=cancel_midway, daemon=True)]:
            thread.start()
        claimed = [client.claim("w-test", []) for _ in jobs]
        outcomes = make_worker(client, tmp_path).process_group(claimed)
    assert outcomes == ["succeeded", "failed", "succeeded", "cancelled"]
    assert "kept no beacon" in jobs[1].failure["error"] and jobs[1].failure["retryable"] is False
    assert ended_at[jobs[3].job_id] < ended_at[jobs[0].job_id]  # settled as it left, not at the group's end
    assert [jobs[i].result["environment"]["group_size"] for i in (0, 2)] == [4, 4]


@pytest.mark.slow  # three learned runs, twice
def test_a_drained_group_resumes_as_a_group(tmp_path):
    require_exact_batching()
    with fake_service() as (service, client):
        fixed = {**GROUPED, "placement": {"kind": "fixed", "layout": "grid", "count": 12}}
        jobs = [service.add_job({**fixed, "seed": s}) for s in (0, 1, 2)]
        worker = make_worker(client, tmp_path)

        def drain_midway():
            while len(jobs[0].history("mse")) < 3:
                time.sleep(0.02)
            worker.draining.set()

        threading.Thread(target=drain_midway, daemon=True).start()
        assert worker.process_group([client.claim("w-test", []) for _ in jobs]) == ["released"] * 3
        assert all(j.checkpoint is not None or protocol.CHECKPOINT_FILE in j.artifacts for j in jobs)
        for job in jobs:  # back in the queue with its checkpoint
            service.add_job(job.spec, checkpoint=job.artifacts[protocol.CHECKPOINT_FILE])
        worker.draining.clear()
        again = [client.claim("w-test", []) for _ in jobs]
        assert all(j.checkpoint for j in again)
        assert worker.process_group(again) == ["succeeded"] * 3
    resumed = [service.jobs[j.job_id].result for j in again]
    assert all(r["environment"]["group_size"] == 3 and r["environment"]["resumed_from_checkpoint"] for r in resumed)
