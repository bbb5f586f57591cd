"""Response bodies of the recording routes (the request body is the file itself)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field


class RecordingOut(BaseModel):
    """A stored recording: its id, sha256, rms and the other ingest features."""

    id: int
    lot: str
    serial: str
    speed_rpm: float
    measured_speed_rpm: float | None = None
    repeat: int | None = None
    sample_rate_hz: float
    units: str
    axis: str | None = None
    rig: str | None = None
    operator: str | None = None
    measured_at: str | None = None
    sha256: str = Field(description="sha256 of the raw bytes, as stored")
    filename: str | None = None
    source_format: str
    n_samples: int
    rms_m_s2: float = Field(description="rms after mean removal [m/s^2]")
    features: dict[str, Any] = Field(description="engine.signals.recording_features at ingest")
    created_at: str
    created_by: str
    duplicate: bool | None = Field(default=None, description="true: these bytes were stored before")
