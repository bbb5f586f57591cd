"""A sequential lot's verdicts in its screening: the rule's final call for each bearing.

The ``screen`` job (``app.lots.tasks.screen``, ``POST /lots/{code}/screen``) screens every
lot the same way; for a lot with a sequential plan it hands its result to
:func:`sequential_calls` before storing it. Each bearing to screen then gets the sequential
rule's call on its recordings, as ``GET .../bearings/{serial}/next`` answers it
(``engine.sequential.next_step`` on the prepared plan):

- the rule is done: its verdict (``pass``, ``fail``, ``marginal``) and ``error_probability``;
- the rig is still measuring it, or it has a recording off the plan's set points:
  ``incomplete`` (not screened yet), the note saying which;

with its path (``sequential``: the set points and repeats in the order taken, the rig time),
and the lot's summary counts again, with the totals against the fixed plan
(``summary.sequential``). R, the stiffness factor and their own verdicts stay what the
screening found on the same recordings. The references keep the fixed plan's verdicts (they
are measured on it: they make the criterion).

So the calls are stored as the screening is, in the job's one transaction, and the results,
the report, both CSVs and the disposition count them as any verdict; a lot without a plan is
screened exactly as before (:func:`sequential_calls` is None for it).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from sqlalchemy.orm import Session

from app.core.bearing_roles import TO_SCREEN
from app.core.errors import Conflict
from app.core.models import Lot, SequentialPlan
from app.lots.sequential import (
    Prepared,
    fixed_plan_recordings,
    fixed_plan_s,
    in_order,
    plan_of,
    prepared,
    recordings_in_order,
    rule_step_of,
)
from engine.screening import BearingResult, Measurement, ScreeningResult
from engine.sequential import Step, path_rig_time_s

__all__ = ["SequentialCalls", "check_screenable", "sequential_calls"]


def check_screenable(session: Session, lot: Lot) -> None:
    """409 when the lot has a sequential plan that cannot make its calls (being prepared,
    failed, or prepared for another criterion): the detail says what to do. A lot on the
    fixed plan, or with a ready plan, passes."""
    plan = plan_of(session, lot)
    if plan is not None:
        prepared(session, lot, plan)


@dataclass(frozen=True)
class SequentialCalls:
    """The rule's call and path for each measured bearing to screen of a sequential lot.

    Attributes
    ----------
    paths : dict
        serial -> the bearing's ``sequential`` member (:func:`sequential_calls`).
    calls : dict
        serial -> (verdict, error probability or None, note, verdict basis).
    plan : dict
        What ``summary.sequential`` says of the plan the calls were made on.
    """

    paths: dict[str, dict[str, Any]]
    calls: dict[str, tuple[str, float | None, str, str]]
    plan: dict[str, Any]

    def screened(self, outcome: ScreeningResult) -> ScreeningResult:
        """``outcome`` with the bearings to screen called by the rule (module docstring)."""
        bearings = []
        for b in outcome.bearings:
            call = self.calls.get(b.serial) if b.role == TO_SCREEN else None
            if call is None:
                bearings.append(b)
                continue
            verdict, error_probability, note, basis = call
            bearings.append(_called(b, verdict, error_probability, note, basis))
        return outcome.with_bearings(bearings)

    def columns(self) -> dict[str, Any]:
        """The paths as columns (``screenings.sequential_json``: the lot page's section reads
        these, a tenth of the screening's JSON): ``plan_job_id``, ``serial`` and one list per
        member of the paths (``action``, ``verdict``, ``error_probability``, ``recordings``,
        ``steps``, ``next``, ``rig_time_s``, ``last_recording_id``, ``stopped_at``)."""
        serials = list(self.paths)
        names = ("action", "verdict", "error_probability", "recordings", "steps", "next",
                 "rig_time_s", "last_recording_id", "stopped_at")  # fmt: skip
        out: dict[str, Any] = {"plan_job_id": self.plan["plan_job_id"], "serial": serials}
        out.update({n: [self.paths[s].get(n) for s in serials] for n in names})
        return out

    def annotate(self, result: dict[str, Any]) -> None:
        """Each called bearing's path, and the totals, into the screening's JSON (in place)."""
        done = []
        for b in result.get("bearings", []):
            path = self.paths.get(b.get("serial")) if b.get("role") == TO_SCREEN else None
            if path is not None:
                b["sequential"] = path
                if path["action"] == "done":
                    done.append(path)
        n_fixed, fixed_s = self.plan["fixed_plan_recordings"], self.plan["fixed_plan_rig_time_s"]
        totals = {
            "done": len(done),
            "measuring": sum(1 for p in self.paths.values() if p["action"] == "measure"),
            "off_plan": sum(1 for p in self.paths.values() if p["action"] == "off_plan"),
            "recordings": sum(p["recordings"] for p in done),
            "fixed_recordings": n_fixed * len(done),
            "rig_time_s": sum(p["rig_time_s"] for p in done),
            "fixed_rig_time_s": fixed_s * len(done),
        }
        totals["saved"] = 1.0 - totals["rig_time_s"] / totals["fixed_rig_time_s"] if done else None
        result["summary"] = {**result.get("summary", {}), "sequential": {**self.plan, **totals}}


def _called(
    b: BearingResult, verdict: str, error_probability: float | None, note: str, basis: str
) -> BearingResult:
    # The screening's own note (why R is incomplete) stays after the rule's.
    return replace(
        b,
        verdict=verdict,
        error_probability=error_probability,
        note=note if not b.note else f"{note}; {b.note}",
        verdict_basis=basis,
    )


def _plan_json(plan: SequentialPlan, model: Prepared) -> dict[str, Any]:
    a, b = model.rule.thresholds
    return {
        "plan_job_id": plan.job_id,
        "false_accept_rate": plan.false_accept_rate,
        "false_reject_rate": plan.false_reject_rate,
        "speeds_rpm": list(model.rule.speeds_rpm),
        "max_repeats": plan.max_repeats,
        "remount_allowed": plan.remount_allowed,
        "fail_threshold": a,
        "pass_threshold": b,
        "fixed_plan_recordings": fixed_plan_recordings(plan),
        "fixed_plan_rig_time_s": fixed_plan_s(plan, model),
    }


def _call(step: Step, n: int, n_fixed: int, lr_text: str) -> tuple[str, float | None, str, str]:
    """(verdict, error probability, note, basis) of a bearing from the rule's step."""
    if step.action == "done":
        p = float(step.error_probability or 0.0)
        note = f"sequential: {step.verdict} after {n} of {n_fixed} recordings, error probability {p:.2g}"  # fmt: skip
        basis = (
            f"sequential: {step.verdict} (error probability {p:.2g}) by Wald's test on all "
            f"the bearing's recordings in one likelihood, after {n} of the fixed plan's "
            f"{n_fixed}; {lr_text}"
        )
        return str(step.verdict), p, note, basis
    note = (
        f"sequential: still being measured ({n} of at most {n_fixed} recordings; next "
        f"{step.speed_rpm:g} rpm, repeat {step.repeat})"
    )
    return "incomplete", None, note, f"{note}; {lr_text}"


def sequential_calls(
    session: Session, lot: Lot, measurements: list[Measurement]
) -> SequentialCalls | None:
    """The rule's calls for a sequential lot's bearings to screen, or None for a lot on the
    fixed plan (its screening stays as it is).

    Parameters
    ----------
    session : Session
    lot : Lot
    measurements : list of Measurement
        The lot's measurements as the screening took them (in the criterion's band).

    Returns
    -------
    SequentialCalls or None
        ``paths``: serial -> ``action`` (``done`` or ``measure``), ``verdict``,
        ``error_probability``, ``likelihood_ratio``, ``recordings``, ``steps``
        ([speed_rpm, repeat] in the order taken), ``next`` ([speed_rpm, repeat] or None),
        ``rig_time_s`` (``engine.sequential.path_rig_time_s``), ``last_recording_id`` (the
        calls hold while the bearing has no later recording), ``stopped_at``; a bearing
        with a recording off the plan has ``action`` ``off_plan`` and ``problem``.
        Raises the 409 of :func:`check_screenable` when the plan cannot make its calls.
    """
    plan = plan_of(session, lot)
    if plan is None:
        return None
    model = prepared(session, lot, plan)
    n_fixed = fixed_plan_recordings(plan)
    order = recordings_in_order(session, lot)
    to_screen = {m.serial for m in measurements if m.role == TO_SCREEN}
    by_serial: dict[str, list[Measurement]] = {}
    for m in in_order([m for m in measurements if m.serial in to_screen], order):
        by_serial.setdefault(m.serial, []).append(m)
    recs: dict[str, list[tuple[float, int, int, Any]]] = {}
    for serial, v, r, rid, at in order:
        if serial in to_screen:
            recs.setdefault(serial, []).append((v, r, rid, at))
    a, b = model.rule.thresholds
    paths: dict[str, dict[str, Any]] = {}
    calls: dict[str, tuple[str, float | None, str, str]] = {}
    for serial, taken in by_serial.items():
        steps = recs.get(serial, [])
        path: dict[str, Any] = {
            "recordings": len(taken),
            "steps": [[v, r] for v, r, _, _ in steps],
            "last_recording_id": steps[-1][2] if steps else None,
            "rig_time_s": path_rig_time_s(model.rule, taken),
        }
        try:
            step = rule_step_of(model, taken, lot.code, serial)
        except Conflict as exc:  # a recording at a set point the plan does not hold
            paths[serial] = {**path, "action": "off_plan", "verdict": None,
                             "error_probability": None, "likelihood_ratio": None,
                             "next": None, "stopped_at": None, "problem": exc.detail}  # fmt: skip
            note = f"sequential: not called, {exc.detail}"
            calls[serial] = ("incomplete", None, note, note)
            continue
        done = step.action == "done"
        lr = step.likelihood_ratio
        lr_text = (
            f"likelihood ratio {lr:.3g} (fail at >= {a:.3g}, pass at <= {b:.3g})"
            if lr is not None
            else "no likelihood ratio yet"
        )
        paths[serial] = {
            **path,
            "action": step.action,
            "verdict": step.verdict,
            "error_probability": step.error_probability,
            "likelihood_ratio": lr,
            "next": None if done else [step.speed_rpm, step.repeat],
            "stopped_at": steps[-1][3].isoformat() if done and steps else None,
        }
        calls[serial] = _call(step, len(taken), n_fixed, lr_text)
    return SequentialCalls(paths, calls, _plan_json(plan, model))
