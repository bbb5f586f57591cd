"""Designs (geometry + model parameters), their simulations and impact tests.

A design is stored in the JSON forms of ``bearing-screen simulate --design``
and ``--params``, normalised by the engine (``design_to_json`` /
``params_to_json``) so what is stored is what the model uses.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core import audit
from app.core.errors import Invalid, NotFound
from app.core.models import Design, ImpactTest, Job
from engine import finite_json


def _engine_objects(
    design_json: dict[str, Any] | None, params_json: dict[str, Any] | None
) -> tuple[Any, Any]:
    from engine.design import ParameterError, design_from_json
    from engine.dynamics import params_from_json

    try:
        design = design_from_json(design_json)
    except ParameterError as exc:
        raise Invalid(f"design.{exc.key}: {exc.message}") from None
    try:
        params = params_from_json(params_json, design)
    except ParameterError as exc:
        raise Invalid(f"params.{exc.key}: {exc.message}") from None
    return design, params


def design_objects(row: Design) -> tuple[Any, Any]:
    """A stored design's engine objects: ``(BearingDesign, ModelParams)``.

    Parameters
    ----------
    row
        The design row (its JSON forms were normalised by :func:`create_design`).

    Returns
    -------
    tuple
        ``engine.design.BearingDesign`` and ``engine.dynamics.ModelParams``.
    """
    return _engine_objects(row.design_json, row.params_json)


MAX_JOB_SPEEDS = 2000
"""Most speeds one simulate job takes (the default sweep has 111)."""
SWEEP_OUTPUT_KEYS = frozenset({"speeds_rpm", "factors", "rms_m_s2", "peak_speed_rpm"})
"""Keys that mark a body as the output of ``bearing-screen simulate --json``."""


def wrap_bare_design(body: Any) -> Any:
    """``POST /designs`` with the design JSON itself as the body (what ``simulate --design``
    reads): ``{"name", "design", "params"}``, its params keys moved to ``params``. The
    output of ``simulate --json`` gives its ``design`` and ``params`` (the rest is results).

    A body with ``design`` or ``params``, or without any design or params key, is left as
    sent (the schema then names what is wrong). Unknown keys of a bare design stay in
    ``design``, so the engine refuses them by name with the list of known keys.
    """
    from engine.design import DESIGN_JSON_KEYS
    from engine.dynamics import PARAMS_JSON_KEYS

    if not isinstance(body, dict):
        return body
    if set(body) >= SWEEP_OUTPUT_KEYS and "design" in body and "params" in body:
        # The output of `simulate --json` holds the design and params that made it.
        design = body["design"] if isinstance(body["design"], dict) else {}
        name = body.get("name") or design.get("name") or "design"
        return {"name": name, "design": body["design"], "params": body["params"]}
    if "design" in body or "params" in body:
        return body
    known = (set(DESIGN_JSON_KEYS) | set(PARAMS_JSON_KEYS)) - {"name"}
    if not known & set(body):
        return body
    params = {k: v for k, v in body.items() if k in PARAMS_JSON_KEYS}
    design = {k: v for k, v in body.items() if k not in PARAMS_JSON_KEYS}
    name = body.get("name") if isinstance(body.get("name"), str) and body.get("name") else "design"
    return {"name": name, "design": design, "params": params or None}


def create_design(
    session: Session,
    *,
    name: str,
    design: dict[str, Any] | None,
    params: dict[str, Any] | None,
    actor: str,
) -> Design:
    """Validate with the engine (422 naming the key) and store the normalised JSON."""
    from engine.design import design_to_json
    from engine.dynamics import params_to_json

    d, p = _engine_objects(design, params)
    row = Design(
        name=name or "design",
        design_json=design_to_json(d),
        params_json=params_to_json(p),
        created_by=actor,
    )
    session.add(row)
    session.flush()
    audit.record(session, actor, "design.create", f"design:{row.id}", name=row.name)
    return row


def get_design(session: Session, design_id: int) -> Design:
    """The design, or 404."""
    row = session.get(Design, design_id)
    if row is None:
        raise NotFound(f"design {design_id} does not exist; create one with POST /api/v1/designs")
    return row


def design_json(session: Session, row: Design) -> dict[str, Any]:
    """The API view: the JSON forms, k_b, characteristic multiples, impact tests, simulations."""
    from engine.design import characteristic_multiples
    from engine.hertz import contact_stiffness

    d, _p = _engine_objects(row.design_json, row.params_json)
    impacts = session.scalars(
        select(ImpactTest).where(ImpactTest.design_id == row.id).order_by(ImpactTest.id)
    )
    sims = session.scalars(
        select(Job).where(Job.design_id == row.id, Job.kind == "simulate").order_by(Job.id)
    )
    return finite_json(
        {
            "id": row.id,
            "name": row.name,
            "design": row.design_json,
            "params": row.params_json,
            "contact_stiffness_n_per_m1_5": d.contact_stiffness or contact_stiffness(d),
            "characteristic_multiples": characteristic_multiples(d),
            "impact_tests": [
                {
                    "id": i.id,
                    "sha256": i.sha256,
                    "created_at": i.created_at.isoformat(),
                    **i.result_json,
                }
                for i in impacts
            ],
            "simulations": [
                {"job_id": j.id, "status": j.status, "url": f"/api/v1/jobs/{j.id}"} for j in sims
            ],
            "created_at": row.created_at.isoformat(),
            "created_by": row.created_by,
        }
    )


def start_simulation(
    session: Session, design_id: int, *, speeds: str | list[float], factors: list[float], actor: str
) -> Job:
    """Queue a speed sweep of a design (checked here, so a bad grid is a 422, not a failed job)."""
    from app.jobs.service import enqueue
    from engine.design import ParameterError
    from engine.sweep import check_speeds, parse_speeds

    get_design(session, design_id)
    try:  # finite, > 0, at most 2000 (a job, not an interactive sweep); a grid is not built past it
        if isinstance(speeds, str):
            grid = parse_speeds(speeds, max_count=MAX_JOB_SPEEDS)
        else:
            grid = check_speeds(speeds, max_count=MAX_JOB_SPEEDS)
    except (ParameterError, ValueError) as exc:
        reason = str(exc).removeprefix("speeds: ")
        raise Invalid(
            f"speeds: {reason}; give 'start:stop:step' in rpm, e.g. '2160:4800:24', or a list "
            f"of 1 to {MAX_JOB_SPEEDS} speeds > 0"
        ) from None
    if not factors or any(not 0 < f <= 10 for f in factors):  # (0, 10] also refuses NaN, inf
        raise Invalid("factors: give 1-10 stiffness factors in (0, 10], e.g. [1.0, 1.5]")
    return enqueue(
        session,
        "simulate",
        {
            "design_id": design_id,
            "speeds_rpm": [float(s) for s in grid],
            "factors": [float(f) for f in factors],
        },
        actor=actor,
        design_id=design_id,
    )


def analyse_impact(
    session: Session,
    design_id: int,
    *,
    samples_m_s2: Any,
    sample_rate_hz: float,
    sha256: str,
    mass_g: float | None,
    band_hz: tuple[float, float] | None,
    actor: str,
) -> dict[str, Any]:
    """Identify f_n, zeta, k_h and c_h from a tap recording (MODEL.md section 5) and keep it."""
    from engine import impact

    row = get_design(session, design_id)
    design, params = _engine_objects(row.design_json, row.params_json)
    if mass_g is None:
        housing = getattr(params, "housing", None)
        if housing is None:
            raise Invalid("mass_g: the design has no housing; give the fixture's modal mass in g")
        mass_kg = float(housing.mass)
    else:
        mass_kg = mass_g / 1000.0
    try:
        result = impact.analyse_impact(
            samples_m_s2, sample_rate_hz, design, params, mass_kg, band_hz=band_hz
        )
    except ValueError as exc:
        raise Invalid(f"file: the impact test cannot be analysed: {exc}") from None
    data = finite_json(result.to_json())
    test = ImpactTest(
        design_id=design_id,
        sha256=sha256,
        sample_rate_hz=sample_rate_hz,
        housing_mass_g=mass_kg * 1000.0,
        result_json=data,
        created_by=actor,
    )
    session.add(test)
    session.flush()
    audit.record(
        session, actor, "design.impact", f"design:{design_id}/impact:{test.id}", sha256=sha256
    )
    return {"id": test.id, "design_id": design_id, "sha256": sha256, **data}
