"""The JSON the pages fetch for themselves (not part of the REST contract)."""

from __future__ import annotations

from pydantic import AliasPath, BaseModel, ConfigDict, Field, computed_field

__all__ = ["JobRecordingOut"]


class JobRecordingOut(BaseModel):
    """A recording an ingest job stored, as the upload page lists it (from a Recording row
    whose ``bearing`` is loaded)."""

    model_config = ConfigDict(from_attributes=True)
    id: int
    serial: str = Field(validation_alias=AliasPath("bearing", "serial"))
    speed_rpm: float
    repeat: int | None
    rms_m_s2: float
    filename: str | None
    lot_code: str = Field(validation_alias=AliasPath("bearing", "lot", "code"), exclude=True)

    @computed_field  # type: ignore[prop-decorator]
    @property
    def url(self) -> str:
        """The bearing page showing this recording's spectra."""
        return f"/lots/{self.lot_code}/bearings/{self.serial}?recording={self.id}"
