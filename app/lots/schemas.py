"""Request and response bodies of the lot, bearing, criterion and results routes."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, field_validator, model_validator

from app.core.bearing_roles import REFERENCE, TO_SCREEN, BearingRole
from app.core.deps import CODE_PATTERN, CODE_RULE, MAX_ID, WHOLE_NUMBER, IsoTime, leave_out_or_give
from app.recordings.formats import MAX_SPEED_RPM


class LotCreate(BaseModel):
    """``POST /lots``."""

    model_config = ConfigDict(extra="forbid", strict=True)
    code: str = Field(pattern=CODE_PATTERN, examples=["LOT-2026-001"], description=CODE_RULE)
    design_id: Annotated[int, Field(ge=1, le=MAX_ID), WHOLE_NUMBER] | None = Field(
        default=None, description="a design from POST /designs"
    )
    notes: str | None = Field(default="", max_length=10_000)
    supplier: str | None = Field(
        default=None,
        max_length=200,
        examples=["Acme Bearings"],
        description="who made the lot; lots are tracked across time per supplier and design "
        "(trends, ISO 2859-1 switching rules)",
    )
    batch: str | None = Field(default=None, max_length=100, description="the supplier's batch")
    date_code: str | None = Field(
        default=None, max_length=40, examples=["2026-W50"], description="the supplier's date code"
    )

    @field_validator("supplier", "batch", "date_code")
    @classmethod
    def _blank_is_none(cls, value: str | None) -> str | None:
        value = value.strip() if value is not None else None
        return value or None


EDITABLE = ("design_id", "notes", "supplier", "batch", "date_code")
"""The fields ``PATCH /lots/{code}`` changes."""


class LotUpdate(BaseModel):
    """``PATCH /lots/{code}``: the fields sent are changed, the others kept.

    The code (it is in every URL), the status and the criterion (``PUT
    /lots/{code}/criterion``) are not edited here. The schema states that
    ``clear_criterion`` goes only beside ``design_id``; that something must change is in
    words (a model-level anyOf makes client generators drop the model).
    """

    model_config = ConfigDict(
        extra="forbid",
        strict=True,
        json_schema_extra={"dependentRequired": {"clear_criterion": ["design_id"]}},
    )
    design_id: Annotated[int, Field(ge=1, le=MAX_ID), WHOLE_NUMBER] | None = Field(
        default=None,
        description="a design from POST /designs; null removes the lot's design. Refused (409) "
        "while a criterion or screen job of the lot runs, and while a criterion from the model "
        "is in force unless clear_criterion",
    )
    notes: str | None = Field(default=None, max_length=10_000, description="replaces the notes")
    supplier: str | None = Field(
        default=None,
        max_length=200,
        description="who made the lot (blank or null removes it). Refused (409) once a decision "
        "of the lot counts in its supplier's ISO 2859-1 switching history",
    )
    batch: str | None = Field(default=None, max_length=100, description="the supplier's batch")
    date_code: str | None = Field(
        default=None, max_length=40, description="the supplier's date code"
    )
    clear_criterion: StrictBool = Field(
        default=False,
        description="with a new design_id: also clear the criterion from the model (derived from "
        'the old design); derive it again with PUT /lots/{code}/criterion {"source": "model"}',
    )

    @field_validator("supplier", "batch", "date_code")
    @classmethod
    def _blank_is_none(cls, value: str | None) -> str | None:
        value = value.strip() if value is not None else None
        return value or None

    @model_validator(mode="after")
    def _something(self) -> LotUpdate:
        if not self.model_fields_set & set(EDITABLE):
            raise ValueError(f"nothing to change: give one or more of {', '.join(EDITABLE)}")
        if "clear_criterion" in self.model_fields_set and "design_id" not in self.model_fields_set:
            raise ValueError("clear_criterion: goes with a new design_id; give design_id too")
        return self


MIN_THRESHOLD = 0.01
MAX_THRESHOLD = 100.0
"""The range of a criterion's threshold on R (nominal bearings sit near 2, faulty near 0.5)."""


class Criterion(BaseModel):
    """The criterion in force (``bearing-screen screen --json``'s ``criterion``)."""

    model_config = ConfigDict(extra="allow")
    reference_speed_rpm: float
    fault_speed_rpm: float
    threshold: float
    source: str | None
    band_hz: list[float] | None = Field(
        default=None,
        description="the band [lo, hi] Hz the measured rms are taken in to screen: the model's "
        "measurement band (params band_hz) for a criterion from the model, else null (plain rms)",
    )


class LotOut(BaseModel):
    """A lot with its criterion, counts and latest screening summary."""

    # Built from the lot's row by lots.service.lot_out, the counts, the criterion in
    # force and the latest screening's summary and time given beside it (RowWith).
    model_config = ConfigDict(from_attributes=True)
    code: str
    design_id: int | None
    notes: str
    supplier: str | None
    batch: str | None
    date_code: str | None
    status: str
    criterion: Criterion | None
    bearings: int
    recordings: int
    summary: dict[str, Any] | None = Field(
        description="the latest screening's summary (null before one). The headline numbers "
        "are per role: to_screen {n, counts, pass_rate} (the bearings screened for grease) and "
        "references {n, counts, decided, agree, agreement} (reference bearings, nominal or "
        "under-lubricated on purpose: agree of decided match their grease). n_bearings, "
        "counts and pass_rate count every bearing, references included; by_role is the "
        "engine's per-role split"
    )
    screened_at: IsoTime | None
    created_at: IsoTime
    updated_at: IsoTime
    created_by: str


class BearingCreate(BaseModel):
    """``POST /lots/{code}/bearings``: a reference bearing comes with its grease fraction
    (the schema says so: ``if`` role is reference ``then`` grease_fraction is a number)."""

    model_config = ConfigDict(
        extra="forbid",
        strict=True,
        json_schema_extra={
            "if": {"properties": {"role": {"const": REFERENCE}}, "required": ["role"]},
            "then": {
                "required": ["grease_fraction"],
                "properties": {"grease_fraction": {"type": "number"}},
            },
        },
    )
    serial: str = Field(pattern=CODE_PATTERN, examples=["B0001"], description=CODE_RULE)
    role: BearingRole = TO_SCREEN
    grease_fraction: float | None = Field(
        default=None,
        gt=0,
        le=1,
        description="known grease fraction of a reference: 1.0, 0.5, 0.25 ...",
    )


class BearingOut(BaseModel):
    """A bearing with its recordings and latest result."""

    # Built from the bearing's row by lots.service.bearing_out, the lot's code, the
    # recordings and the latest verdict given beside it (RowWith).
    model_config = ConfigDict(from_attributes=True)
    lot: str
    serial: str
    role: str
    grease_fraction: float | None
    created_at: IsoTime
    created_by: str
    recordings: list[dict[str, Any]]
    result: dict[str, Any] | None


class CriterionIn(BaseModel):
    """``PUT /lots/{code}/criterion``: by hand (both speeds), or ``{"source": ...}`` to derive it.

    One of two bodies: both speeds without ``source``, or ``source`` without a speed (a
    field sent as null counts as sent: leave it out). Said in words, not as a oneOf:
    client generators drop a model whose schema is a oneOf of required sets.
    """

    model_config = ConfigDict(extra="forbid", strict=True)
    reference_speed_rpm: float | None = Field(
        default=None, gt=0, le=MAX_SPEED_RPM, json_schema_extra=leave_out_or_give
    )
    fault_speed_rpm: float | None = Field(
        default=None, gt=0, le=MAX_SPEED_RPM, json_schema_extra=leave_out_or_give
    )
    threshold: float | None = Field(
        default=None,
        ge=MIN_THRESHOLD,
        le=MAX_THRESHOLD,
        description="R below it fails (default 1.0)",
        json_schema_extra=leave_out_or_give,
    )
    source: Literal["references", "model"] | None = Field(
        default=None, json_schema_extra=leave_out_or_give
    )

    @model_validator(mode="after")
    def _one_way(self) -> CriterionIn:
        manual = bool(self.model_fields_set & {"reference_speed_rpm", "fault_speed_rpm"})
        if self.source is not None and manual:
            raise ValueError(
                "give either reference_speed_rpm and fault_speed_rpm (by hand) or source "
                "('references' or 'model'), not both"
            )
        if self.source is None and (
            self.reference_speed_rpm is None or self.fault_speed_rpm is None
        ):
            raise ValueError(
                "give both reference_speed_rpm and fault_speed_rpm, or source: 'references' / 'model'"
            )
        return self


class BearingResultOut(BaseModel):
    """One bearing's row of the lot's results table (as the lot page's table shows it)."""

    serial: str
    role: str
    grease_fraction: float | None
    ratio: float | None = Field(description="R = rms(s_ref) / rms(s_fault)")
    ratio_uncertainty: float | None
    ratio_verdict: str | None
    stiffness_factor: float | None = Field(description="k/k_b from the rms-speed curve")
    stiffness_factor_interval: list[float] | None = Field(description="[lo, hi]")
    stiffness_verdict: str | None
    verdict: str = Field(description="pass, marginal, fail or incomplete")
    verdict_basis: str
    basis: str = Field(description="which verdict ruled: ratio, stiffness_factor or sequential")
    disagreement: str | None = Field(description="when R's and k's verdicts differ, which ruled")
    rms_ref_m_s2: float | None = Field(description="median rms at s_ref [m/s^2]")
    rms_fault_m_s2: float | None = Field(description="median rms at s_fault [m/s^2]")
    recordings: int
    speeds: int
    note: str | None


class BearingResultsPage(BaseModel):
    """``GET /lots/{code}/results/bearings``: one page of the latest screening's bearings."""

    lot: str
    screening_id: int
    screened_at: IsoTime
    total: int = Field(description="the bearings of the lot's table")
    matched: int = Field(description="of them, those the search and the filter keep")
    page: int
    pages: int = Field(description="at least 1")
    size: int
    bearings: list[BearingResultOut]
