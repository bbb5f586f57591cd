"""The commands with a Dask cluster: ``serve`` refusing an unreachable scheduler in one
line, ``serve --workers 2`` running jobs on the cluster, ``simulate`` and ``screen
--executor`` giving what they give without it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.cli import main
from app.simulation import FAST_PARAMS, write_test_lot
from engine.dynamics import params_to_json
from tests.servers import ROOT, cli, free_port, server_env

FAST = {"settle_s": 0.06, "record_s": 0.02}


def _closed_port() -> str:
    """A loopback address where nothing listens."""
    return f"tcp://127.0.0.1:{free_port()}"


def test_serve_with_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path: Path) -> None:
    env = server_env(tmp_path / "data", {"BEARING_SCREEN_EXECUTOR": _closed_port()})
    env["BEARING_SCREEN_EXECUTOR_TIMEOUT_S"] = "1"
    started = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "serve", "--port", str(free_port())],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("error: BEARING_SCREEN_EXECUTOR") and "within 1 s" in lines[0]
    assert "dask scheduler" in lines[0]
    assert time.monotonic() - started < 60  # 1 s to connect, not Dask's 30 s


def test_simulate_with_an_unreachable_scheduler_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("BEARING_SCREEN_EXECUTOR_TIMEOUT_S", "1")
    params = tmp_path / "params.json"
    params.write_text(json.dumps(FAST))
    code = main(["simulate", "--params", str(params), "--executor", _closed_port()])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: BEARING_SCREEN_EXECUTOR / --executor")


def test_simulate_on_the_cluster_writes_what_one_process_writes(
    tmp_path: Path, dask_cluster: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    params = tmp_path / "params.json"
    params.write_text(json.dumps(FAST))
    out = {}
    for name, where in (("cluster", ["--executor", dask_cluster.scheduler_address]),
                        ("here", ["--workers", "1"])):  # fmt: skip
        out[name] = tmp_path / f"{name}.json"
        args = ["simulate", "--params", str(params), "--speeds", "3600:4100:25", *where]
        assert main([*args, "--json", str(out[name])]) == 0
    printed = capsys.readouterr().out
    assert f"Dask cluster {dask_cluster.scheduler_address}, 2 threads" in printed
    assert json.loads(out["cluster"].read_text()) == json.loads(out["here"].read_text())


def test_screen_with_the_model_on_the_cluster_equals_local(
    tmp_path: Path, dask_cluster: Any
) -> None:
    lot = write_test_lot(tmp_path / "lot.zip", 0, 0, 2, 2, repeats=1, seed=5)
    design, params = tmp_path / "design.json", tmp_path / "params.json"
    design.write_text("{}")
    params.write_text(json.dumps(params_to_json(FAST_PARAMS)))
    model = ["--criterion", "model", "--design", str(design), "--params", str(params)]
    out = {}
    for name, where in (("cluster", ["--executor", dask_cluster.scheduler_address]),
                        ("here", ["--workers", "1"])):  # fmt: skip
        out[name] = tmp_path / f"{name}.json"
        args = ["screen", str(lot.path), *model, *where, "--quiet", "--json", str(out[name])]
        assert main(args) == 0
    assert json.loads(out["cluster"].read_text()) == json.loads(out["here"].read_text())
    refused = ["screen", str(lot.path), "--executor", dask_cluster.scheduler_address]
    assert main(refused) == 2  # the cluster runs the model: only with --criterion model


def _children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def _wait_healthy(url: str, proc: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        assert proc.poll() is None, log.read_text()
        try:
            if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"serve --workers 2 did not answer: {log.read_text()}")


def test_serve_with_two_web_processes_runs_jobs_on_the_cluster(
    tmp_path: Path, dask_cluster: Any
) -> None:
    data, port = tmp_path / "data", free_port()
    env = server_env(data, {"BEARING_SCREEN_EXECUTOR": dask_cluster.scheduler_address})
    token = cli(data, "token", "create", "--role", "qa", "--name", "two").stdout.split()[-1]
    qa = {"Authorization": f"Bearer {token}"}
    log = tmp_path / "serve.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--workers", "2"],
            cwd=ROOT, env=env, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        _wait_healthy(url, proc, log)
        assert len([p for p in _children(proc.pid) if _is_python(p)]) >= 2
        with httpx.Client(base_url=url, timeout=60) as c:
            params = {**params_to_json(FAST_PARAMS), "settle_s": 0.04, "record_s": 0.02}
            design = c.post("/api/v1/designs", json={"params": params}, headers=qa).json()
            jobs = [
                c.post(f"/api/v1/designs/{design['id']}/simulate", headers=qa).json()
                for _ in range(4)
            ]
            for job in jobs:
                assert _wait(c, job, qa)["status"] == "done"
    finally:
        os.killpg(proc.pid, 15)
        proc.wait(timeout=30)


def _is_python(pid: int) -> bool:
    try:
        return "python" in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return False


def _wait(c: httpx.Client, job: dict, headers: dict, timeout_s: float = 240) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        body = c.get(job["url"], headers=headers).json()
        if body["status"] in ("done", "failed"):
            return body
        assert time.monotonic() < deadline, body
        time.sleep(0.2)
