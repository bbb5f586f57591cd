"""The demo's lot screened sequentially, beside the fixed-plan one, by a rig over REST.

:func:`seed_sequential_lot` serves the demo's app on a free port of this process
(:func:`app.simulation.rig.serving`) and, as qa and a rig would over HTTP: creates the lot
(the demo's design), posts its references' recordings (measured on the fixed plan: they
make the criterion) as a lot zip, derives the criterion from them, opts the lot in to
sequential testing (its job prepares the rule), then plays the rig
(:func:`app.simulation.rig.play_rig`) on its bearings to screen until each has its
verdict, and screens the lot, which stores those calls as its verdicts. The bearings are
drawn from the demo lot's curves (:func:`app.simulation.lot_from_family`: the model's
recordings, new gains and noise), with the demo lot's two borderline bearings (the hard
cases), so no model runs again but the rule's family.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.auth.service import create_token
from app.core.db import session_scope
from app.simulation._family_lots import lot_from_family
from app.simulation._lot import SerialNames, SimulatedLot
from app.simulation._zip import lot_zip_bytes
from app.simulation.rig import RestClient, RigError, RigRun, play_rig, references_only, serving

__all__ = ["SEQUENTIAL_LOT", "seed_sequential_lot"]

SEQUENTIAL_LOT = "DEMO-2026-SEQ"
"""The demo's lot screened sequentially."""
_RATES = {"false_accept_rate": 0.01, "false_reject_rate": 0.05}


def _wait(client: RestClient, job: dict[str, Any], what: str, timeout_s: float = 600) -> None:
    deadline = time.monotonic() + timeout_s
    while job["status"] not in ("done", "failed"):
        if time.monotonic() > deadline:
            raise RigError(f"{what}: job {job['id']} still {job['status']}")
        time.sleep(0.2)
        job = client.request("GET", f"/api/v1/jobs/{job['id']}").json()
    if job["status"] != "done":
        raise RigError(f"{what}: job {job['id']} failed: {job.get('error')}")


def _post(client: RestClient, method: str, path: str, ok: int, what: str, **kw: Any) -> Any:
    answer = client.request(method, path, **kw)
    if answer.status_code != ok:
        raise RigError(f"{what}: {answer.status_code} {answer.content[:300]!r}")
    return answer.json()


def _set_up_lot(qa: RestClient, lot: SimulatedLot, design_id: int) -> dict[str, Any]:
    """The lot, its references' zip, the criterion, the opt-in; the ready plan."""
    base = f"/api/v1/lots/{SEQUENTIAL_LOT}"
    body = {
        "code": SEQUENTIAL_LOT,
        "design_id": design_id,
        "notes": "Screened sequentially by a simulated rig (GET .../bearings/{serial}/next): "
        "each bearing stops once its verdict is sure; the references on the fixed plan.",
    }
    _post(qa, "POST", "/api/v1/lots", 201, "the sequential lot", json_body=body)
    zip_bytes = lot_zip_bytes(references_only(lot), fmt="f32")
    headers = {"Content-Type": "application/zip"}
    job = _post(qa, "POST", f"{base}/uploads", 202, "its references", content=zip_bytes,
                headers=headers)  # fmt: skip
    _wait(qa, job, "its references' zip")
    job = _post(qa, "PUT", f"{base}/criterion", 202, "its criterion",
                json_body={"source": "references"})  # fmt: skip
    _wait(qa, job, "its criterion")
    job = _post(qa, "PUT", f"{base}/sequential", 202, "its opt-in", json_body=_RATES)
    _wait(qa, job, "its sequential plan (the model's curve family)")
    plan: dict[str, Any] = qa.request("GET", f"{base}/sequential").json()
    return plan


def _with_borderline(lot: SimulatedLot, family: SimulatedLot) -> SimulatedLot:
    """``lot`` and the demo lot's borderline bearings (half the grease loss, R near 1: the
    hard cases that take the longest plan), with their recordings."""
    names = SerialNames()
    serials = {names.borderline.format(i + 1) for i in range(len(family.bearings))}
    hard = [b for b in family.bearings if b.serial in serials]
    taken = {b.serial for b in hard}
    recordings = [r for r in family.recordings if r.serial in taken]
    return replace(lot, bearings=lot.bearings + hard, recordings=lot.recordings + recordings)


def seed_sequential_lot(
    app: Any,
    family: SimulatedLot,
    *,
    factory: sessionmaker[Session],
    design_id: int,
    n_unknown: int,
    n_references: int,
    seed: int,
    say: Callable[[str], None],
) -> list[RigRun]:
    """Make and screen the sequential demo lot (module docstring); the rig's runs.

    Parameters
    ----------
    app : FastAPI
        The demo's app (``app.main.create_app`` on its settings), served here meanwhile.
    family : SimulatedLot
        The demo lot, simulated by the model with the repeats the plan allows.
    factory : sessionmaker
        The demo's database (the rig's and qa's tokens are made there).
    design_id : int
    n_unknown, n_references : int
        Bearings to screen, and references per grease group.
    seed : int
    say : callable
        Prints a line of progress.

    Returns
    -------
    list of RigRun
    """
    lot = _with_borderline(lot_from_family(
        family, speeds_rpm=family.speeds_rpm, n_nominal_refs=n_references,
        n_under_refs=n_references, n_unknown=n_unknown, under_share_unknown=0.3,
        repeats=family.repeats, seed=seed,
    ), family)  # fmt: skip
    with session_scope(factory) as session:
        qa_token = create_token(session, role="qa", name="demo-sequential-qa", actor="cli:demo")[1]
        rig_token = create_token(session, role="rig", name="demo-rig", actor="cli:demo")[1]
    with serving(app) as url:
        qa = RestClient(url, qa_token)
        say(f"[demo] {SEQUENTIAL_LOT}: references posted, criterion and sequential plan "
            f"prepared over REST at {url} ...")  # fmt: skip
        plan = _set_up_lot(qa, lot, design_id)
        fixed = plan["fixed_plan_recordings"]

        def progress(run: RigRun) -> None:
            path = " -> ".join(f"{s:g}" for s, _, _ in run.steps)
            say(f"[demo]   rig: {run.serial} {run.verdict} after {len(run.steps)} of {fixed} "
                f"recordings ({path} rpm)")  # fmt: skip

        runs = play_rig(RestClient(url, rig_token), SEQUENTIAL_LOT, lot, progress=progress)
        # The screening stores each bearing's call: the results, report and disposition count them.
        job = _post(qa, "POST", f"/api/v1/lots/{SEQUENTIAL_LOT}/screen", 202, "its screening")
        _wait(qa, job, "its screening (the sequential calls stored)")
    taken = sum(len(r.steps) for r in runs)
    if runs:
        say(f"[demo] {SEQUENTIAL_LOT}: {len(runs)} bearings screened sequentially with {taken} "
            f"recordings, the fixed plan takes {fixed * len(runs)} "
            f"({100 * (1 - taken / (fixed * len(runs))):.0f} % fewer)")  # fmt: skip
    return runs
