"""A claiming process for queue tests: claim until the queue is empty (groups of up to
argv[3] jobs, default 1), complete each job, print the claimed job ids as JSON."""

import json
import sys

import httpx

url, worker_id = sys.argv[1], sys.argv[2]
max_jobs = int(sys.argv[3]) if len(sys.argv) > 3 else 1
headers = {"Authorization": "Bearer wrk-token"}
claimed = []
with httpx.Client(base_url=url, headers=headers, timeout=60) as client:
    while True:
        res = client.post("/api/v1/worker/claim", json={"worker_id": worker_id, "max_jobs": max_jobs})
        if res.status_code == 204:
            break
        res.raise_for_status()
        first = res.json()
        for job in [first, *first.get("group", [])]:
            claimed.append(job["job_id"])
            result = {"kind": "localization", "spec": job["spec"], "metrics": {"rmse": 0.1},
                      "history": {"iteration": []}, "timing": {},
                      "environment": {"versions": {}, "device": "cpu", "seed": 0}}
            done = client.post(f"/api/v1/worker/jobs/{job['job_id']}/complete",
                               json={"worker_id": worker_id, "result": result},
                               headers={"X-Lease-Token": job["lease_token"]})
            done.raise_for_status()
print(json.dumps(claimed))
