"""Request bodies of the design routes (the engine validates the design and params keys)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator


class DesignCreate(BaseModel):
    """``POST /designs``: the design and params JSON of ``bearing-screen simulate``.

    Either ``{"name", "design": {...}, "params": {...}}`` (the files of ``simulate
    --design`` and ``--params``), or the design file itself as the whole body (model
    params keys may stand beside its keys).
    """

    model_config = ConfigDict(extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _bare_design(cls, data: Any) -> Any:
        from app.designs.service import wrap_bare_design

        return wrap_bare_design(data)

    name: str = Field(default="design", max_length=200)
    design: dict[str, Any] | None = Field(
        default=None, description="as `simulate --design`; missing keys: Table 1 defaults"
    )
    params: dict[str, Any] | None = Field(
        default=None, description="as `simulate --params`; missing keys: MODEL.md defaults"
    )


class SimulateIn(BaseModel):
    """``POST /designs/{id}/simulate``: the sweep grid."""

    model_config = ConfigDict(extra="forbid")
    speeds: str | list[float] = Field(
        default="2160:4800:24", description="'start:stop:step' [rpm] or a list"
    )
    factors: list[float] = Field(default=[1.0, 1.5], description="contact stiffness factors")


class DesignOut(BaseModel):
    """A design with k_b, characteristic multiples, impact tests and simulations."""

    model_config = ConfigDict(extra="allow")
    id: int
    name: str
    design: dict[str, Any]
    params: dict[str, Any]
    contact_stiffness_n_per_m1_5: float
    characteristic_multiples: dict[str, float]
    impact_tests: list[dict[str, Any]]
    simulations: list[dict[str, Any]]
    created_at: str
    created_by: str
