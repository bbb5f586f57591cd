"""ORM tables (SQLAlchemy 2 typed style). docs/ARCHITECTURE.md "Data" describes what each holds.

Times are timezone-aware UTC. Units are in the column names where not SI. Ids and the
columns that refer to them are :data:`ID`: BIGINT on PostgreSQL, and SQLite's INTEGER
(a rowid alias) there.
Migrations in ``migrations/`` create exactly this schema; a test checks that
Alembic's autogenerate finds no difference.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from app.core.bearing_roles import TO_SCREEN

NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

JOB_STATUSES = ("queued", "running", "done", "failed")
INSPECTION_MODES = ("100%", "sampling")
SEVERITIES = ("normal", "tightened", "reduced")
DECISIONS = ("accept", "reject", "incomplete")


ID = BigInteger().with_variant(Integer, "sqlite")
"""The type of every id and of every column referring to one: 64 bits on PostgreSQL (ids up
to ``app.core.deps.MAX_ID``); SQLite's INTEGER PRIMARY KEY, already 64 bits, keeps its
rowid autoincrement there."""


def utcnow() -> dt.datetime:
    """Now, timezone-aware UTC."""
    return dt.datetime.now(dt.UTC)


class UTCDateTime(TypeDecorator[dt.datetime]):
    """A timestamp stored in UTC and read back timezone-aware (SQLite drops the zone)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        if value is not None and value.tzinfo is not None:
            value = value.astimezone(dt.UTC)
        return value

    def process_result_value(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=dt.UTC)
        return value


class Base(DeclarativeBase):
    """Declarative base with constraint names fixed (Alembic batch mode needs names)."""

    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map = {
        int: ID,
        dt.datetime: UTCDateTime(),
        dict[str, Any]: JSON,
        list[Any]: JSON,
    }


class Design(Base):
    """A bearing design and model parameters, in the JSON form of ``bearing-screen simulate``."""

    __tablename__ = "designs"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    design_json: Mapped[dict[str, Any]]
    params_json: Mapped[dict[str, Any]]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    created_by: Mapped[str] = mapped_column(String(200))


class ImpactTest(Base):
    """An impact-test recording of a design's fixture and what was identified from it."""

    __tablename__ = "impact_tests"
    id: Mapped[int] = mapped_column(primary_key=True)
    design_id: Mapped[int] = mapped_column(ForeignKey("designs.id"), index=True)
    sha256: Mapped[str] = mapped_column(ForeignKey("blobs.sha256"))
    sample_rate_hz: Mapped[float] = mapped_column(Float)
    housing_mass_g: Mapped[float | None] = mapped_column(Float)
    result_json: Mapped[dict[str, Any]]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    created_by: Mapped[str] = mapped_column(String(200))


class Lot(Base):
    """A production lot; the criterion in force lives on it."""

    __tablename__ = "lots"
    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(100), unique=True)
    design_id: Mapped[int | None] = mapped_column(ForeignKey("designs.id"))
    notes: Mapped[str] = mapped_column(Text, default="")
    supplier: Mapped[str | None] = mapped_column(String(200), index=True)
    batch: Mapped[str | None] = mapped_column(String(100))
    date_code: Mapped[str | None] = mapped_column(String(40))
    status: Mapped[str] = mapped_column(String(20), default="open")
    reference_speed_rpm: Mapped[float | None] = mapped_column(Float)
    fault_speed_rpm: Mapped[float | None] = mapped_column(Float)
    threshold: Mapped[float] = mapped_column(Float, default=1.0)
    criterion_source: Mapped[str | None] = mapped_column(String(20))
    criterion_json: Mapped[dict[str, Any] | None]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    created_by: Mapped[str] = mapped_column(String(200))

    bearings: Mapped[list[Bearing]] = relationship(back_populates="lot", order_by="Bearing.id")


class Bearing(Base):
    """One bearing of a lot: to screen (``unknown``) or a ``reference`` of known grease."""

    __tablename__ = "bearings"
    __table_args__ = (UniqueConstraint("lot_id", "serial", name="uq_bearings_lot_serial"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    lot_id: Mapped[int] = mapped_column(ForeignKey("lots.id"), index=True)
    serial: Mapped[str] = mapped_column(String(100))
    role: Mapped[str] = mapped_column(String(20), default=TO_SCREEN)
    grease_fraction: Mapped[float | None] = mapped_column(Float)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    created_by: Mapped[str] = mapped_column(String(200))

    lot: Mapped[Lot] = relationship(back_populates="bearings")
    recordings: Mapped[list[Recording]] = relationship(
        back_populates="bearing", order_by="Recording.id"
    )


class Blob(Base):
    """Raw bytes of an upload, stored once by sha256 under the data dir, never altered."""

    __tablename__ = "blobs"
    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    size_bytes: Mapped[int] = mapped_column(Integer)
    path: Mapped[str] = mapped_column(String(300))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Recording(Base):
    """One measurement of one bearing at one speed set point, with its ingest features."""

    __tablename__ = "recordings"
    __table_args__ = (
        UniqueConstraint(
            "bearing_id", "speed_rpm", "sha256", name="uq_recordings_bearing_speed_sha"
        ),
        # One recording per bearing, speed and repeat (concurrent uploads: the database says).
        UniqueConstraint(
            "bearing_id", "speed_rpm", "repeat", name="uq_recordings_bearing_speed_repeat"
        ),
    )
    id: Mapped[int] = mapped_column(primary_key=True)
    bearing_id: Mapped[int] = mapped_column(ForeignKey("bearings.id"), index=True)
    speed_rpm: Mapped[float] = mapped_column(Float)
    measured_speed_rpm: Mapped[float | None] = mapped_column(Float)
    repeat: Mapped[int | None] = mapped_column(Integer)
    sample_rate_hz: Mapped[float] = mapped_column(Float)
    units: Mapped[str] = mapped_column(String(10), default="m/s^2")
    axis: Mapped[str | None] = mapped_column(String(20))
    rig: Mapped[str | None] = mapped_column(String(100))
    operator: Mapped[str | None] = mapped_column(String(100))
    measured_at: Mapped[dt.datetime | None]
    sha256: Mapped[str] = mapped_column(ForeignKey("blobs.sha256"), index=True)
    filename: Mapped[str | None] = mapped_column(String(300))
    source_format: Mapped[str] = mapped_column(String(20))
    n_samples: Mapped[int] = mapped_column(Integer)
    rms_m_s2: Mapped[float] = mapped_column(Float)
    features_json: Mapped[dict[str, Any]]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    created_by: Mapped[str] = mapped_column(String(200))

    bearing: Mapped[Bearing] = relationship(back_populates="recordings")


class Job(Base):
    """Heavy work run by the executor; picked up only once its creating transaction committed.

    A running job is held by its claim: ``owner`` names the claiming process and the
    claim, and ``lease_expires_at`` is renewed by that process while the job runs; only
    an expired lease lets another process re-queue it. ``attempts`` counts the runs that
    started.
    """

    __tablename__ = "jobs"
    __table_args__ = (Index("ix_jobs_status_id", "status", "id"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(40))
    payload_json: Mapped[dict[str, Any]]
    status: Mapped[str] = mapped_column(String(10), default="queued")
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    error: Mapped[str | None] = mapped_column(Text)
    result_json: Mapped[dict[str, Any] | None]
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    owner: Mapped[str | None] = mapped_column(String(120))
    lease_expires_at: Mapped[dt.datetime | None]
    lot_id: Mapped[int | None] = mapped_column(ForeignKey("lots.id"), index=True)
    design_id: Mapped[int | None] = mapped_column(ForeignKey("designs.id"))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    started_at: Mapped[dt.datetime | None]
    finished_at: Mapped[dt.datetime | None]
    created_by: Mapped[str] = mapped_column(String(200))


class Screening(Base):
    """One screening of a lot: the JSON of ``bearing-screen screen --json``."""

    __tablename__ = "screenings"
    id: Mapped[int] = mapped_column(primary_key=True)
    lot_id: Mapped[int] = mapped_column(ForeignKey("lots.id"), index=True)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id"))
    criterion_json: Mapped[dict[str, Any]]
    summary_json: Mapped[dict[str, Any]]
    result_json: Mapped[dict[str, Any]]
    result_csv: Mapped[str] = mapped_column(Text, default="")
    recordings_json: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)
    """The lot's recordings counted as the screening read them (``app.lots.reads``), so
    that its first view need not count them again; null for screenings stored before."""
    view_json: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)
    """What the lot page shows of it, compact (``app.reports.table.lot_view_data``), so that
    its first view need not read ``result_json`` whole; null for screenings stored before."""
    # A lot screened sequentially: each bearing's call and path as columns (the lot page's
    # section reads these, not the whole JSON); null for the fixed plan.
    sequential_json: Mapped[dict[str, Any] | None]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    created_by: Mapped[str] = mapped_column(String(200))


class Result(Base):
    """Per-bearing outcome of a screening (R, verdict), for queries across lots."""

    __tablename__ = "results"
    __table_args__ = (
        UniqueConstraint("screening_id", "bearing_id", name="uq_results_screening_bearing"),
    )
    id: Mapped[int] = mapped_column(primary_key=True)
    screening_id: Mapped[int] = mapped_column(ForeignKey("screenings.id"), index=True)
    bearing_id: Mapped[int] = mapped_column(ForeignKey("bearings.id"), index=True)
    ratio: Mapped[float | None] = mapped_column(Float)
    verdict: Mapped[str] = mapped_column(String(20))


class InspectionPlan(Base):
    """How a lot is inspected: 100 % screening, or an ISO 2859-1 single sampling plan.

    For sampling, ``code_letter``, ``sample_size``, ``accept`` (Ac) and ``reject`` (Re)
    are those of ``engine.sampling.single_plan`` after the standard's arrows. For 100 %
    they are null but ``sample_size`` (the lot size). The latest row of a lot is in force.
    """

    __tablename__ = "inspection_plans"
    id: Mapped[int] = mapped_column(primary_key=True)
    lot_id: Mapped[int] = mapped_column(ForeignKey("lots.id"), index=True)
    mode: Mapped[str] = mapped_column(String(10))
    lot_size: Mapped[int] = mapped_column(Integer)
    level: Mapped[str | None] = mapped_column(String(4))
    aql: Mapped[float | None] = mapped_column(Float)
    severity: Mapped[str | None] = mapped_column(String(10))
    code_letter: Mapped[str | None] = mapped_column(String(2))
    sample_size: Mapped[int] = mapped_column(Integer)
    accept: Mapped[int | None] = mapped_column(Integer)
    reject: Mapped[int | None] = mapped_column(Integer)
    source: Mapped[str] = mapped_column(String(300), default="")
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    created_by: Mapped[str] = mapped_column(String(200))


class Disposition(Base):
    """A decision on a lot (accept, reject, incomplete), who made it and from which plan.

    An admin's override is a new row with ``override_reason`` and ``overrides_id``
    (the row it overrides); the latest row of a lot is in force.
    """

    __tablename__ = "dispositions"
    id: Mapped[int] = mapped_column(primary_key=True)
    lot_id: Mapped[int] = mapped_column(ForeignKey("lots.id"), index=True)
    plan_id: Mapped[int] = mapped_column(ForeignKey("inspection_plans.id"))
    screening_id: Mapped[int | None] = mapped_column(ForeignKey("screenings.id"))
    decision: Mapped[str] = mapped_column(String(12))
    inspected: Mapped[int] = mapped_column(Integer, default=0)
    nonconforming: Mapped[int] = mapped_column(Integer, default=0)
    pending: Mapped[int] = mapped_column(Integer, default=0)
    reason: Mapped[str] = mapped_column(Text, default="")
    decided_by: Mapped[str] = mapped_column(String(200))
    decided_at: Mapped[dt.datetime] = mapped_column(default=utcnow, index=True)
    overrides_id: Mapped[int | None] = mapped_column(ForeignKey("dispositions.id"))
    override_reason: Mapped[str | None] = mapped_column(Text)


class SwitchingState(Base):
    """The ISO 2859-1 clause 9 state (normal, tightened, reduced) of a supplier and design.

    Recomputed by ``engine.sampling`` from the lots' decisions in order; ``state_json``
    holds the counters (switching score, recent outcomes) and ``reason`` says why.
    ``supplier`` is "" for lots without one; ``design_id`` null for lots without a design.
    The row is unique on (supplier, design_key): ``design_key`` is the design id, 0 for
    none, as a unique constraint lets NULLs repeat (SQLite and PostgreSQL alike).
    """

    __tablename__ = "switching_states"
    __table_args__ = (
        UniqueConstraint("supplier", "design_key", name="uq_switching_states_supplier_design"),
    )
    id: Mapped[int] = mapped_column(primary_key=True)
    supplier: Mapped[str] = mapped_column(String(200), default="")
    design_id: Mapped[int | None] = mapped_column(ForeignKey("designs.id"))
    design_key: Mapped[int] = mapped_column(default=0)  # design_id, 0 for none
    severity: Mapped[str] = mapped_column(String(10), default="normal")
    discontinued: Mapped[bool] = mapped_column(Boolean, default=False)
    reason: Mapped[str] = mapped_column(Text, default="")
    state_json: Mapped[dict[str, Any]]
    last_lot_id: Mapped[int | None] = mapped_column(ForeignKey("lots.id"))
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class SwitchingEvent(Base):
    """One step of a supplier's ISO 2859-1 switching history, with the state after it.

    ``kind`` is ``lot`` (a decision on original inspection; ``lot_id`` and
    ``disposition_id`` name it) or an event a person recorded (``irregular_production``,
    ``other_conditions``: 9.3.4 b, c; ``corrective_action``: 9.4), with ``actor`` and
    ``note`` (who and why). ``reduced_allowed`` is the setting in force when the step
    was taken, so replaying the history after a change of settings keeps the past.
    """

    __tablename__ = "switching_events"
    id: Mapped[int] = mapped_column(primary_key=True)
    supplier: Mapped[str] = mapped_column(String(200), default="")
    design_id: Mapped[int | None] = mapped_column(ForeignKey("designs.id"))
    design_key: Mapped[int] = mapped_column(default=0)  # design_id, 0 for none
    kind: Mapped[str] = mapped_column(String(24))
    lot_id: Mapped[int | None] = mapped_column(ForeignKey("lots.id"))
    disposition_id: Mapped[int | None] = mapped_column(ForeignKey("dispositions.id"))
    reduced_allowed: Mapped[bool] = mapped_column(Boolean, default=True)
    severity: Mapped[str] = mapped_column(String(10), default="normal")  # after the step
    discontinued: Mapped[bool] = mapped_column(Boolean, default=False)
    state_json: Mapped[dict[str, Any]]
    actor: Mapped[str] = mapped_column(String(200))
    note: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)

    __table_args__ = (Index("ix_switching_events_stream", "supplier", "design_key", "id"),)


class ChartBaseline(Base):
    """The lots a design's (and supplier's) control limits are computed from (Phase I).

    ``supplier`` is "" for all suppliers of the design; ``design_key`` the design id, 0
    for lots without one. ``lot_codes`` are the lots chosen (given, or those screened
    between ``date_from`` and ``date_to`` when it was set). The latest row of a design
    and supplier is in force; older ones are its history.
    """

    __tablename__ = "chart_baselines"
    id: Mapped[int] = mapped_column(primary_key=True)
    design_id: Mapped[int | None] = mapped_column(ForeignKey("designs.id"))
    design_key: Mapped[int] = mapped_column(default=0)
    supplier: Mapped[str] = mapped_column(String(200), default="")
    date_from: Mapped[dt.date | None]
    date_to: Mapped[dt.date | None]
    lot_codes: Mapped[list[Any]]
    reason: Mapped[str] = mapped_column(Text, default="")
    created_by: Mapped[str] = mapped_column(String(200))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)

    __table_args__ = (Index("ix_chart_baselines_scope", "design_key", "supplier", "id"),)


class SequentialPlan(Base):
    """A lot screened sequentially: each bearing stops once its verdict is sure.

    The target error rates and the longest plan a bearing may take (set points, repeats
    per set point, whether it may be remounted); ``criterion_json`` is the lot's criterion
    the plan was prepared for and ``family_json`` / ``noise_json`` the curve family and the
    noise model prepared for it by the ``sequential`` job ``job_id`` (null until it is done).
    ``thresholds`` is ``wald`` (Wald's stopping thresholds) or ``calibrated``: then the job
    also stores ``fail_scale`` / ``pass_scale``, the powers of Wald's thresholds that its
    simulation of the lot calibrated (``engine.advisor.calibrate_sequential``).
    One row per lot; a lot without one keeps the fixed plan.
    """

    __tablename__ = "sequential_plans"
    id: Mapped[int] = mapped_column(primary_key=True)
    lot_id: Mapped[int] = mapped_column(ForeignKey("lots.id"), unique=True)
    false_accept_rate: Mapped[float] = mapped_column(Float)
    false_reject_rate: Mapped[float] = mapped_column(Float)
    speeds_rpm: Mapped[list[Any]]
    max_repeats: Mapped[int] = mapped_column(Integer)
    remount_allowed: Mapped[bool] = mapped_column(Boolean)
    criterion_json: Mapped[dict[str, Any]]
    family_json: Mapped[dict[str, Any] | None]
    noise_json: Mapped[dict[str, Any] | None]
    thresholds: Mapped[str] = mapped_column(String(12), default="wald", server_default="wald")
    fail_scale: Mapped[float | None] = mapped_column(Float)
    pass_scale: Mapped[float | None] = mapped_column(Float)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id"))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    created_by: Mapped[str] = mapped_column(String(200))


class User(Base):
    """A person who logs in at /login; the password is stored as a salted scrypt hash."""

    __tablename__ = "users"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    role: Mapped[str] = mapped_column(String(10))
    password_hash: Mapped[str] = mapped_column(String(300))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    disabled_at: Mapped[dt.datetime | None]


class ApiToken(Base):
    """A bearer token for a rig or script; only the token's sha256 is kept."""

    __tablename__ = "tokens"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100))
    role: Mapped[str] = mapped_column(String(10))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    prefix: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    created_by: Mapped[str] = mapped_column(String(200))
    revoked_at: Mapped[dt.datetime | None]


class WebSession(Base):
    """A browser session (the signed cookie carries its id) and its CSRF token."""

    __tablename__ = "sessions"
    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    csrf_token: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[dt.datetime]

    user: Mapped[User] = relationship()


class AuditEntry(Base):
    """Who did what and when: one row for every write."""

    __tablename__ = "audit"
    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[dt.datetime] = mapped_column(default=utcnow, index=True)
    actor: Mapped[str] = mapped_column(String(200))
    action: Mapped[str] = mapped_column(String(60))
    target: Mapped[str] = mapped_column(String(300))
    detail_json: Mapped[dict[str, Any]]


class LoginFailure(Base):
    """Failed logins of one account (``account:NAME``) or address (``address:IP``), shared
    by every web process (app.auth.throttle); a row is pruned once its last failure is
    older than the longest lock-out."""

    __tablename__ = "login_failures"
    key: Mapped[str] = mapped_column(String(300), primary_key=True)
    failures: Mapped[int] = mapped_column(Integer)
    locked_until: Mapped[dt.datetime | None]
    last_failure: Mapped[dt.datetime] = mapped_column(index=True)


class IdempotencyKey(Base):
    """The answer given to a request with an ``Idempotency-Key``, replayed on a retry."""

    __tablename__ = "idempotency_keys"
    actor: Mapped[str] = mapped_column(String(200), primary_key=True)
    key: Mapped[str] = mapped_column(String(200), primary_key=True)
    method: Mapped[str] = mapped_column(String(10))
    path: Mapped[str] = mapped_column(String(500))
    status_code: Mapped[int] = mapped_column(Integer)
    response_json: Mapped[dict[str, Any]]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
