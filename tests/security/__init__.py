"""The security review's findings (issue "Trustworthy results I"), each a test that failed
before the fix. Service findings run on SQLite and PostgreSQL (the ``database_url`` fixture).

1  forged results ............ test_leases.py
2  code from a checkpoint .... test_worker_end_to_end.py; tests/worker/test_checkpoints.py,
                               tests/worker/test_queue_worker.py (crafted, planted, mismatched files)
3  memory DoS, 413s .......... test_bodies.py
4  success before commit ..... test_durability.py
5  500s ...................... test_validation.py; tests/service/test_schemathesis.py (stateless
                               and stateful along the OpenAPI links, both databases)
6  accepted but wrong ........ test_validation.py
7  leaks ..................... test_leaks.py, test_leases.py (idempotency, worker scope)
8  slow and stuck ............ test_bodies.py (stalled bodies, heartbeat cap), test_validation.py
                               (PNG size); tests/beaconlib/test_interrupt.py and
                               tests/worker/test_serve_processes.py (cancel/SIGTERM in long builds)
9  worker faults ............. tests/worker/test_client.py (upload retries), tests/worker/
                               test_queue_worker.py (failed hand-in), test_artifact_store.py (orphans)
10 bugs ...................... tests/worker/test_serve_processes.py (served selection job),
                               tests/beaconlib/test_network.py (coarse + signal_csv),
                               tests/test_packaging.py (non-editable install migrates)
11 flaky under load .......... tests/worker/test_local_run.py (threads pinned and recorded; resume
                               bit-exact across processes); tests/conftest.py (a database per session)

Issue #25 "Hostile uploads" (same rule: each failed before its fix, both databases):
1  lock held while parsing ... test_upload_lock.py
2  unbounded reader costs .... test_upload_costs.py (each bound a 413 naming it; linear work)
3  the nine 500s ............. test_upload_costs.py, test_reader_fuzz.py (random and mutated files)
4  stored but unreadable ..... test_upload_costs.py; test_json_bodies.py (strict numbers, UTF-8)
5  leaderboard overflow ...... test_leaderboard.py (and DELETE /runs/{id})
6  names ending in a newline . test_names.py
7  terminal escapes .......... test_control_characters.py
8  scratch, headers, workers . test_scratch.py, test_serving.py
"""
