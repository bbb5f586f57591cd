"""The job object of the REST contract, built from its row."""

from __future__ import annotations

import datetime as dt
from typing import Any, Literal

from pydantic import AliasChoices, BaseModel, ConfigDict, Field, computed_field


class JobOut(BaseModel):
    """A job: what, how far, and its result or error."""

    # Built from the job's row: JobOut.model_validate(job).

    model_config = ConfigDict(from_attributes=True)

    id: int
    kind: str
    status: Literal["queued", "running", "done", "failed"]
    progress: float = Field(ge=0, le=1, description="fraction done, 0-1")
    error: str | None = None
    result: dict[str, Any] | None = Field(
        default=None, validation_alias=AliasChoices("result", "result_json")
    )
    attempts: int
    created_at: dt.datetime
    started_at: dt.datetime | None = None
    finished_at: dt.datetime | None = None

    @computed_field(description="where to poll this job")  # type: ignore[prop-decorator]
    @property
    def url(self) -> str:
        """``/api/v1/jobs/{id}``."""
        return f"/api/v1/jobs/{self.id}"
