"""An experiment's recording is built once per state of its runs (service.pages.experiments,
artifacts.BuiltFiles): a reload streams the kept file, a new metric point or a finished run
builds it again, and a burst of requests builds it once."""

from __future__ import annotations

import threading

import rerun  # noqa: F401 (the recording's own module needs it)

from service.pages import recording
from tests.service.conftest import make_client
from tests.service.helpers import SMOKE, claim, held, result_doc, sign_in_form, submit


def test_the_recording_is_built_once_per_state_of_its_runs(migrated_url, tmp_path, monkeypatch):
    builds = []
    real = recording.experiment_recording

    def counted(name, runs):
        builds.append(len(runs))
        return real(name, runs)

    monkeypatch.setattr(recording, "experiment_recording", counted)
    with make_client(migrated_url, tmp_path) as client:
        experiment = submit(client, {"spec": SMOKE, "sweep": {"seed": [0, 1]}}).json()
        assert sign_in_form(client, follow_redirects=False).status_code == 303
        path = f"/ui/experiments/{experiment['id']}/recording.rrd"
        first = client.get(path)
        assert first.status_code == 200 and first.content
        assert client.get(path).content == first.content
        assert builds == [2]  # the reload read the kept file
        job = claim(client).json()
        beat = client.post(f"/api/v1/worker/jobs/{job['job_id']}/heartbeat", headers=held(job),
                           json={"worker_id": "w1", "progress": 0.5,
                                 "metrics": [{"name": "loss", "iteration": 1, "value": 0.5}]})
        assert beat.status_code == 200, beat.text
        client.get(path)
        assert builds == [2, 2]  # a new point: built again
        done = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete", headers=held(job),
                           json={"worker_id": "w1", "result": result_doc(job, {"rmse": 0.2})})
        assert done.status_code == 204
        client.get(path)
        client.get(path)
        assert builds == [2, 2, 2]
        # many at once: one build (one at a time per process, the others read its file)
        assert client.delete(f"/api/v1/runs/{job['run_id']}", headers={"Authorization": "Bearer adm-token"}
                             ).status_code == 204
        answers = []
        threads = [threading.Thread(target=lambda: answers.append(client.get(path).status_code)) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert answers == [200] * 6 and builds == [2, 2, 2, 1]
        assert len(list((tmp_path / "artifacts" / ".recordings").glob("*.rrd"))) == 4
