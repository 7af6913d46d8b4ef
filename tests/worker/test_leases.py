"""A job's lease kept alive (``worker.leases``): the heartbeat loop against a scripted client —
what each answer does to the shared state, with no service and no sleep (the loop's interval
is 0 and the script ends it)."""

from __future__ import annotations

from datetime import UTC, datetime

from beaconlib import protocol
from worker.client import Lease, LeaseGone, Unreachable
from worker.leases import JobControl, heartbeats, renew

LEASE = Lease(job_id=7, token="t", worker_id="w")


class Scripted:
    """A client whose heartbeats answer from ``answers`` in turn (an exception is raised); at
    its last answer it sets ``control.done``, which ends the loop."""

    def __init__(self, control: JobControl, answers: list):
        self.control, self.answers, self.sent = control, list(answers), []

    def heartbeat(self, lease, progress, metrics):
        self.sent.append((lease.job_id, progress, list(metrics)))
        answer = self.answers.pop(0)
        if not self.answers:
            self.control.done.set()
        if isinstance(answer, Exception):
            raise answer
        return protocol.HeartbeatReply(cancel_requested=answer, lease_expires_at=datetime.now(UTC))


def _beat(control: JobControl, answers: list) -> Scripted:
    client = Scripted(control, answers)
    heartbeats(client, LEASE, control, interval=0, progress_seconds=0)
    return client


def test_a_cancel_asked_for_reaches_the_training_thread():
    control = JobControl()
    _beat(control, [False, True])
    assert control.cancel_requested and not control.lease_lost


def test_a_lost_lease_ends_the_beats_and_says_so():
    control = JobControl()
    client = _beat(control, [False, LeaseGone("409"), False])
    assert control.lease_lost and len(client.sent) == 2  # nothing after the loss


def test_points_an_unreachable_service_missed_go_with_the_next_beat():
    control = JobControl()
    control.set_progress(3, 4)
    control.add_metrics(3, {"mse": 0.5})
    client = _beat(control, [Unreachable("503"), False, False])
    point = {"name": "mse", "iteration": 3, "value": 0.5}
    assert client.sent[0] == (7, 0.75, [point]) and client.sent[1] == (7, 0.75, [point])
    assert client.sent[2][2] == []  # sent once it got through


def test_a_refused_batch_is_dropped_and_the_lease_still_renewed():
    control = JobControl()
    control.add_metrics(1, {"mse": 1.0})
    client = _beat(control, [ValueError("422"), False])
    assert client.sent[1][2] == [] and not control.lease_lost


def test_progress_is_clamped_and_an_unknown_total_reports_nothing():
    control = JobControl()
    control.set_progress(5, 0)
    assert control.progress is None
    control.set_progress(12, 10)
    assert control.progress == 1.0


def test_a_batch_is_bounded_and_what_is_given_back_goes_first():
    control = JobControl()
    control.add_metrics(1, {f"m{i}": float(i) for i in range(7)})
    first = control.take(limit=5)
    assert [p["name"] for p in first] == [f"m{i}" for i in range(5)]
    control.give_back(first)
    assert [p["name"] for p in control.take()] == [f"m{i}" for i in range(7)]


def test_the_renewal_before_a_hand_in_drops_the_pending_points():
    control = JobControl()
    control.add_metrics(2, {"mse": 0.1})
    control.set_progress(1, 2)
    client = Scripted(control, [False])
    renew(client, LEASE, control)
    assert client.sent == [(7, 0.5, [])] and control.take() == []
