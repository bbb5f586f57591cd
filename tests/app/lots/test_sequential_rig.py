"""A simulated rig screens a lot sequentially over real HTTP: ``bearing-screen serve`` in a
subprocess, the rig (``app.simulation.rig``) asking ``next``, posting each recording the
model made for that set point and repeat, until every bearing has its verdict."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from app.core.db import make_engine, make_sessionmaker
from app.simulation import make_test_lot
from app.simulation.rig import RestClient, RigRun, play_rig, rig_bearings
from tests.app.lots.helpers import sequential_lot, wait_job
from tests.pg import database_url_for
from tests.servers import LiveServer, start_server, stop_server, tokens_for

CODE = "SEQ-RIG"


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveServer, Path]]:
    data_dir = tmp_path_factory.mktemp("rig") / "data"
    server = start_server(data_dir)
    try:
        yield server, data_dir
    finally:
        stop_server(server)


def test_a_simulated_rig_drives_bearings_to_their_verdicts(
    live: tuple[LiveServer, Path],
) -> None:
    server, data_dir = live
    lot = make_test_lot(4, 4, 4, 3, repeats=2, seed=11)
    # The tokens straight into the server's database (the CLI would take seconds).
    engine = make_engine(database_url_for(data_dir))
    headers = tokens_for(make_sessionmaker(engine))
    engine.dispose()
    qa = headers["qa"]
    with httpx.Client(base_url=server.url, timeout=60) as client:
        plan = sequential_lot(client, qa, CODE, lot)
    rig_token = headers["rig"]["Authorization"].removeprefix("Bearer ")
    seen: list[RigRun] = []
    runs = play_rig(RestClient(server.url, rig_token), CODE, lot, progress=seen.append)
    assert [r.serial for r in runs] == rig_bearings(lot) == [r.serial for r in seen]
    truth = {"nominal": "pass", "under-lubricated": "fail"}
    for run in runs:  # the test lot's bearings are all clear cases (no borderline ones)
        assert run.verdict == truth[run.truth], run
        assert run.error_probability is not None and run.error_probability < 0.05, run
        assert 1 <= len(run.steps) <= plan["fixed_plan_recordings"], run
        assert {s for s, _, _ in run.steps} <= set(plan["speeds_rpm"]), run
    taken = sum(len(r.steps) for r in runs)
    assert taken < 0.6 * plan["fixed_plan_recordings"] * len(runs), [r.steps for r in runs]
    # What the rig was told is what the service says now.
    with httpx.Client(base_url=server.url, headers=qa, timeout=60) as client:
        for run in runs:
            step = client.get(f"/api/v1/lots/{CODE}/bearings/{run.serial}/next").json()
            assert (step["action"], step["verdict"]) == ("done", run.verdict)
            assert step["recordings_taken"] == len(run.steps)
        # Screened, the lot's results hold what the rig was told, each with its error probability.
        wait_job(client, {}, client.post(f"/api/v1/lots/{CODE}/screen").json())
        by = {b["serial"]: b for b in client.get(f"/api/v1/lots/{CODE}/results").json()["bearings"]}
        for run in runs:
            assert by[run.serial]["verdict"] == run.verdict
            assert by[run.serial]["error_probability"] == run.error_probability
