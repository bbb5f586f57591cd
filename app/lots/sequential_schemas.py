"""Bodies of the sequential-testing routes: the lot's plan, and the rig's next step.

The next step is one object whose ``action`` says which of its optional members are set,
not a oneOf of two objects: client generators drop a model whose schema is a oneOf.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, model_validator

from app.core.deps import WHOLE_NUMBER, IsoTime, leave_out_or_give
from app.lots.sequential import MAX_RATE, MAX_REPEATS, MAX_SET_POINTS, MIN_RATE
from app.recordings.formats import MAX_SPEED_RPM

Rate = Annotated[float, Field(ge=MIN_RATE, le=MAX_RATE)]
SetPoint = Annotated[float, Field(gt=0, le=MAX_SPEED_RPM)]


class SequentialPlanIn(BaseModel):
    """``PUT /lots/{code}/sequential``: the target error rates and, optionally, the longest
    plan a bearing may take (by default the set points and repeats of the lot's recordings,
    with the criterion's two speeds)."""

    model_config = ConfigDict(extra="forbid", strict=True)
    false_accept_rate: Rate = Field(
        examples=[0.01],
        description=f"the chance to pass an under-lubricated bearing, {MIN_RATE}-{MAX_RATE}",
    )
    false_reject_rate: Rate = Field(
        examples=[0.05],
        description=f"the chance to fail a nominal bearing, {MIN_RATE}-{MAX_RATE}",
    )
    speeds_rpm: list[SetPoint] | None = Field(
        default=None,
        min_length=2,
        max_length=MAX_SET_POINTS,
        description="the set points a bearing may be measured at [rpm]; they must hold the "
        "criterion's reference and fault speeds (default: the lot's recorded set points and "
        "the criterion's)",
        json_schema_extra=leave_out_or_give,
    )
    max_repeats: Annotated[int, Field(ge=1, le=MAX_REPEATS), WHOLE_NUMBER] | None = Field(
        default=None,
        description="recordings per set point at most (default: the most the lot's "
        "recordings have, else 2)",
        json_schema_extra=leave_out_or_give,
    )
    remount_allowed: StrictBool = Field(
        default=True, description="a repeat may be taken on a new mounting of the bearing"
    )
    thresholds: Literal["wald", "calibrated"] = Field(
        default="wald",
        description="the stopping thresholds: wald (Wald's, each bearing's own error below the "
        "targets wherever it stops) or calibrated (their powers set by simulating the lot "
        "until its class rates meet the targets: fewer recordings; the job takes seconds "
        "longer)",
    )

    @model_validator(mode="after")
    def _no_null(self) -> SequentialPlanIn:
        for name in ("speeds_rpm", "max_repeats"):
            if name in self.model_fields_set and getattr(self, name) is None:
                raise ValueError(
                    f"{name}: leave it out for the default, or give a value (not null)"
                )
        return self


class SequentialPlanOut(BaseModel):
    """A lot's sequential plan and whether its rule is ready (``status``); for a lot on the
    fixed plan ``status`` is ``fixed`` and the plan's members are null."""

    lot: str
    status: Literal["fixed", "preparing", "ready", "failed"] = Field(
        description="fixed: the lot is on the fixed plan (PUT opts it in); preparing: the job "
        "job_id readies the curve family and noise model; ready: GET "
        ".../bearings/{serial}/next answers; failed: error says why"
    )
    false_accept_rate: float | None = None
    false_reject_rate: float | None = None
    speeds_rpm: list[float] | None = None
    max_repeats: int | None = None
    remount_allowed: bool | None = None
    thresholds: Literal["wald", "calibrated"] | None = None
    fail_scale: float | None = Field(
        default=None,
        description="calibrated: the fail threshold is Wald's A to this power (null: Wald's, "
        "or not calibrated yet)",
    )
    pass_scale: float | None = Field(
        default=None, description="calibrated: the pass threshold is Wald's B to this power"
    )
    fixed_plan_recordings: int | None = Field(
        default=None,
        description="recordings per bearing on the fixed plan: set points x repeats (a "
        "mounting each), what the rig time saved is counted against",
    )
    error: str | None = None
    job_id: int | None = None
    noise_source: str | None = Field(
        default=None,
        description='where the noise model came from: "lot CODE" (fitted) or "defaults"',
    )
    created_by: str | None = None
    created_at: IsoTime | None = None
    updated_at: IsoTime | None = None


class NextStepOut(BaseModel):
    """What the rig does next with a bearing: measure (``speed_rpm``, ``repeat``, ``remount``)
    or stop (``verdict``, ``error_probability``); the members of the other action are null."""

    action: Literal["measure", "done"] = Field(
        description="measure: post a recording at speed_rpm with this repeat number, then ask "
        "again; done: the bearing's verdict is sure enough (or its longest plan is used up)"
    )
    speed_rpm: float | None = Field(default=None, description="measure: the set point [rpm]")
    repeat: int | None = Field(
        default=None, description="measure: the repeat number to post the recording with"
    )
    remount: bool | None = Field(
        default=None, description="measure: mount the bearing again before this recording"
    )
    verdict: Literal["pass", "fail", "marginal"] | None = Field(
        default=None, description="done: the verdict (marginal only at the end of the plan)"
    )
    error_probability: float | None = Field(
        default=None, description="done: the chance that the verdict is wrong"
    )
    likelihood_ratio: float | None = Field(
        default=None,
        description="p(recordings | under-lubricated) / p(recordings | nominal) so far: the "
        "rule fails the bearing once it reaches its upper threshold, passes it at the lower",
    )
    recordings_taken: int = Field(description="the bearing's recordings so far")
    fixed_plan_recordings: int = Field(description="what the fixed plan would take")
