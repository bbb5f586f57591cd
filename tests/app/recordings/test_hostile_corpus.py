"""Every hostile or malformed file of tests/data/hostile/ through the real upload routes.

tests/data/hostile/cases.json lists each input (a committed file, or a recipe of
tests/reliability/bombs.py run here), its route, the status it must get and a fragment
of the detail; a refusal must leave no row and no file behind.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.reliability import bombs
from tests.servers import Service, running_service

HOSTILE = Path(__file__).resolve().parents[2] / "data" / "hostile"
CASES = json.loads((HOSTILE / "cases.json").read_text())["cases"]


def _case_id(case: dict) -> str:
    return case.get("file") or f"{case['recipe']}({case['args']})"


@pytest.fixture(scope="module")
def hostile(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Service]:
    # The real limits (not the 5 MB of make_settings): the bombs must meet the zip limits.
    with running_service(tmp_path_factory.mktemp("hostile") / "data", max_upload_mb=256) as svc:
        c, qa, rig = svc.client, svc.headers["qa"], svc.headers["rig"]
        assert c.post("/api/v1/lots", json={"code": "HOST"}, headers=qa).status_code == 201
        r = c.post("/api/v1/lots/HOST/bearings", json={"serial": "B1"}, headers=rig)
        assert r.status_code == 201
        yield svc


def test_the_corpus_is_complete() -> None:
    files = {p.name for p in HOSTILE.iterdir() if p.suffix not in (".json", ".py")}
    listed = {c["file"] for c in CASES if "file" in c}
    assert files == listed  # every file has its expected answer, every case its file
    assert len(CASES) >= 30


@pytest.mark.parametrize("case", CASES, ids=[_case_id(c) for c in CASES])
def test_hostile_input_is_refused_with_its_reason(
    hostile: Service, case: dict, tmp_path: Path
) -> None:
    if "file" in case:
        body = (HOSTILE / case["file"]).read_bytes()
    else:
        body = getattr(bombs, case["recipe"])(tmp_path / "attack.bin", **case["args"]).read_bytes()
    url = (
        "/api/v1/lots/HOST/uploads"
        if case["route"] == "zip"
        else "/api/v1/lots/HOST/bearings/B1/recordings?speed_rpm=3000&sample_rate_hz=25600"
    )
    before = hostile.snapshot()
    r = hostile.client.post(
        url, content=body, headers=hostile.headers["rig"] | {"Content-Type": case["content_type"]}
    )
    assert r.status_code == case["status"], r.text
    assert case["fragment"] in r.json()["detail"], r.text
    assert hostile.snapshot() == before
