"""Jobs of the service on a LocalCluster: a sweep and a calibration split over its workers,
and a worker killed under a job.

The service runs in this process (``running_service``, real HTTP through the ASGI app)
with ``BEARING_SCREEN_EXECUTOR`` set to the cluster; each job runs on a Dask worker,
which splits its batch over the cluster's two threads. What the service answers is
compared with the same job body run here, in one process.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import Any

import pytest

from app.core.db import session_scope
from app.designs import tasks as design_tasks
from app.designs.service import design_objects, get_design
from app.jobs.pool import inflight_limit
from app.jobs.tasks import TaskContext
from app.lots.service import get_lot, lot_measurements
from app.simulation import FAST_PARAMS, write_test_lot
from engine import finite_json, screening
from engine.dynamics import TASKS_PER_PART, params_to_json
from tests.servers import Service, running_service

FAST = params_to_json(FAST_PARAMS)
LONG = {**FAST, "settle_s": 1.2, "record_s": 0.05}
"""With 160 speeds x 2 factors, a sweep of some 10 s of CPU: long enough to kill a worker under it."""


@pytest.fixture(scope="module")
def cluster_service(dask_cluster: Any, tmp_path_factory: pytest.TempPathFactory) -> Any:
    data = tmp_path_factory.mktemp("cluster-svc") / "data"
    with running_service(data, executor=dask_cluster.scheduler_address) as svc:
        yield svc


def _in_one_process(svc: Service, job: dict, kind: str, payload: dict) -> dict:
    """The job's body run here, without a cluster, on the same database and data."""
    ctx = TaskContext(
        job_id=job["id"],
        factory=svc.factory,
        data_dir=svc.settings.resolved_data_dir,
        actor="cli:test",
    )
    return getattr(design_tasks, kind)(ctx, payload)


def _prefixes_run(client: Any) -> set[str]:
    """The task prefixes (function names) the scheduler has seen."""
    return set(client.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.task_prefixes)))


def test_the_in_flight_limit_is_the_clusters_size(cluster_service: Service) -> None:
    executor = cluster_service.app.state.executor.executor  # type: ignore[attr-defined]
    assert inflight_limit(executor, cluster_service.settings) == 2


def test_sweep_job_split_over_the_cluster_equals_one_process(
    cluster_service: Service, dask_client: Any
) -> None:
    c, qa = cluster_service.client, cluster_service.headers["qa"]
    design_id = c.post("/api/v1/designs", json={"params": FAST}, headers=qa).json()["id"]
    r = c.post(
        f"/api/v1/designs/{design_id}/simulate",
        json={"speeds": "3500:4300:20", "factors": [1.0, 1.5]},
        headers=qa,
    )
    assert r.status_code == 202, r.text
    done = cluster_service.wait_job(r.json(), timeout=180)
    assert done["status"] == "done" and done["attempts"] == 1, done
    # The job ran on a worker, and its batch as parts on the cluster's threads.
    assert {"run_job", "run_part"} <= _prefixes_run(dask_client)  # Dask drops the "_"
    payload = {
        "design_id": design_id,
        "speeds_rpm": done["result"]["speeds_rpm"],
        "factors": [1.0, 1.5],
    }
    assert done["result"] == _in_one_process(cluster_service, done, "simulate", payload)


def _lot_with_design(
    svc: Service, code: str, tmp_path: Path, counts: tuple[int, int, int, int], seed: int
) -> int:
    """A design and lot ``code`` of it, its simulated zip ingested; the design's id."""
    c, qa = svc.client, svc.headers["qa"]
    design_id = c.post("/api/v1/designs", json={"params": FAST}, headers=qa).json()["id"]
    lot = write_test_lot(tmp_path / "lot.zip", *counts, repeats=1, seed=seed)
    r = c.post("/api/v1/lots", json={"code": code, "design_id": design_id}, headers=qa)
    assert r.status_code == 201, r.text
    r = c.post(
        f"/api/v1/lots/{code}/uploads",
        content=lot.path.read_bytes(),
        headers=qa | {"Content-Type": "application/zip"},
    )
    assert svc.wait_job(r.json(), timeout=180)["status"] == "done"
    return int(design_id)


def test_calibration_job_split_over_the_cluster_equals_one_process(
    cluster_service: Service, tmp_path: Path
) -> None:
    c, qa = cluster_service.client, cluster_service.headers["qa"]
    design_id = _lot_with_design(cluster_service, "CAL-1", tmp_path, (2, 2, 1, 1), seed=3)
    r = c.post(f"/api/v1/designs/{design_id}/calibrate", json={"lot": "CAL-1"}, headers=qa)
    assert r.status_code == 202, r.text
    done = cluster_service.wait_job(r.json(), timeout=300)
    assert done["status"] == "done" and done["attempts"] == 1, done
    payload = {"design_id": design_id, "lot": "CAL-1"}
    assert done["result"] == _in_one_process(cluster_service, done, "calibrate", payload)
    assert done["result"]["calibration"]["groups"]["1"]["overall_factor"] > 0


def _parts_finished(client: Any) -> int:
    """How many batch parts (``engine.dynamics`` tasks) the cluster has finished so far."""

    def count(dask_scheduler: Any) -> int:
        prefix = dask_scheduler.task_prefixes.get("run_part")
        return 0 if prefix is None else int(prefix.state_counts["memory"])

    return int(client.run_on_scheduler(count))


def _model_criterion_here(svc: Service, code: str) -> dict:
    """The criterion from the model of lot ``code``, derived in this process (no cluster)."""
    with session_scope(svc.factory, read_only=True) as session:
        lot = get_lot(session, code)
        design, params = design_objects(get_design(session, lot.design_id))
        data_dir = svc.settings.resolved_data_dir
        measurements = lot_measurements(session, lot, band_hz=params.band, data_dir=data_dir)
    derived = screening.criterion_from_model(measurements, design, params, threshold=1.0)
    return finite_json(derived.to_json())


def test_criterion_and_screen_jobs_split_the_model_over_the_cluster(
    cluster_service: Service, dask_client: Any, tmp_path: Path
) -> None:
    """The criterion from the model (calibration and sweep) and the screening's curve
    family run as parts on the cluster's threads, with one process's numbers."""
    c, qa = cluster_service.client, cluster_service.headers["qa"]
    _lot_with_design(cluster_service, "MOD-1", tmp_path, (2, 2, 2, 2), seed=4)
    before = _parts_finished(dask_client)
    r = c.put("/api/v1/lots/MOD-1/criterion", json={"source": "model"}, headers=qa)
    assert r.status_code == 202, r.text
    done = cluster_service.wait_job(r.json(), timeout=300)
    assert done["status"] == "done" and done["attempts"] == 1, done
    # Calibration and sweep: each batch as 2 threads x TASKS_PER_PART tasks.
    after_criterion = _parts_finished(dask_client)
    assert after_criterion - before >= 2 * 2 * TASKS_PER_PART
    assert done["result"]["criterion"] == _model_criterion_here(cluster_service, "MOD-1")
    r = c.post("/api/v1/lots/MOD-1/screen", headers=qa)
    assert r.status_code == 202, r.text
    screened = cluster_service.wait_job(r.json(), timeout=300)
    assert screened["status"] == "done" and screened["attempts"] == 1, screened
    assert _parts_finished(dask_client) - after_criterion >= 2 * TASKS_PER_PART  # the family


def _worker_running(client: Any, prefix: str, besides: str | None = None) -> str | None:
    """The address of a worker (other than ``besides``) running a task of ``prefix`` now."""
    for address, keys in client.processing().items():
        if address != besides and any(str(key).startswith(prefix) for key in keys):
            return address
    return None


def _kill_worker_under(svc: Service, client: Any, job: dict, which: str) -> None:
    """SIGKILL the worker running the job's task itself (``job``), or another one holding
    one of the job's parts (``part``), once the job has sent its parts out."""
    pids = client.run(os.getpid)  # before: asking takes time the job goes on meanwhile
    deadline = time.monotonic() + 120
    while True:
        body = svc.client.get(job["url"], headers=svc.headers["viewer"]).json()
        assert body["status"] in ("queued", "running"), f"the job ended before a kill: {body}"
        host = _worker_running(client, "run_job")
        part_elsewhere = host and _worker_running(client, "_run_part", besides=host)
        if body["status"] == "running" and part_elsewhere:
            break
        assert time.monotonic() < deadline, f"the job never got under way: {body}"
        time.sleep(0.02)
    os.kill(pids[host if which == "job" else part_elsewhere], signal.SIGKILL)


@pytest.mark.parametrize("which", ["job", "part"])
def test_a_killed_worker_is_one_attempt_and_the_job_ends_done(
    cluster_service: Service, dask_client: Any, which: str
) -> None:
    """Dask does not run the task again behind the job table: the job comes back to the
    dispatcher, is re-queued by the job table's rules (attempt 2), and ends done."""
    c, qa = cluster_service.client, cluster_service.headers["qa"]
    design_id = c.post("/api/v1/designs", json={"params": LONG}, headers=qa).json()["id"]
    r = c.post(
        f"/api/v1/designs/{design_id}/simulate",
        json={"speeds": "3500:4300:5", "factors": [1.0, 1.5]},
        headers=qa,
    )
    assert r.status_code == 202, r.text
    since = time.time()
    _kill_worker_under(cluster_service, dask_client, r.json(), which)
    done = cluster_service.wait_job(r.json(), timeout=300)
    assert done["status"] == "done", done
    # The kill cost one attempt. On a machine so loaded that the scheduler also drops a
    # worker that missed its heartbeats, that loss is counted too, never hidden.
    lost = _workers_lost_since(dask_client, since)
    assert done["attempts"] == 2 or 2 < done["attempts"] <= 1 + lost, (done, lost)


def _workers_lost_since(client: Any, since: float) -> int:
    """Workers the scheduler removed unexpectedly (died, dropped) since ``since``."""
    return sum(
        1
        for stamp, msg in client.get_events("all")
        if stamp >= since and msg.get("action") == "remove-worker" and not msg.get("expected")
    )
