"""A planning function for the planning service's tests that waits at a gate.

The service's workers are spawned processes, so the gate is a file: a request whose id
starts with ``gated-`` waits (at most 60 s) until ``<GATE_DIR>/open-<request_id>`` exists,
then plans as the service does (:func:`snakectl.planner_jobs.plan_job`) and leaves
``<GATE_DIR>/finished-<request_id>``. ``GATE_DIR`` comes from the environment the workers
were spawned with (:data:`GATE_ENV`). A request whose id starts with ``die-`` ends its
worker process at once, as a worker killed by the kernel would end. Other requests plan
at once.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from snakectl.planner_jobs import JobResult, PlanJob, plan_job

GATE_ENV = "SNAKECTL_TEST_PLANNER_GATE"


def gated_plan_job(job: PlanJob) -> JobResult:
    if job.request_id.startswith("die-"):
        os._exit(9)
    if not job.request_id.startswith("gated-"):
        return plan_job(job)
    gate = Path(os.environ[GATE_ENV])
    deadline = time.monotonic() + 60.0
    while not (gate / f"open-{job.request_id}").exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    try:
        return plan_job(job)
    finally:
        (gate / f"finished-{job.request_id}").touch()
