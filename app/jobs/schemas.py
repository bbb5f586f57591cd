"""The job object of the REST contract."""

from __future__ import annotations

import datetime as dt
from typing import Any, Literal

from pydantic import BaseModel, Field

from app.core.models import Job


class JobOut(BaseModel):
    """A job: what, how far, and its result or error."""

    id: int
    kind: str
    status: Literal["queued", "running", "done", "failed"]
    progress: float = Field(ge=0, le=1, description="fraction done, 0-1")
    error: str | None = None
    result: dict[str, Any] | None = None
    attempts: int
    created_at: dt.datetime
    started_at: dt.datetime | None = None
    finished_at: dt.datetime | None = None
    url: str = Field(description="where to poll this job")

    @classmethod
    def of(cls, job: Job) -> JobOut:
        """The API view of a job row."""
        return cls(
            id=job.id,
            kind=job.kind,
            status=job.status,  # type: ignore[arg-type]
            progress=job.progress,
            error=job.error,
            result=job.result_json,
            attempts=job.attempts,
            created_at=job.created_at,
            started_at=job.started_at,
            finished_at=job.finished_at,
            url=f"/api/v1/jobs/{job.id}",
        )
