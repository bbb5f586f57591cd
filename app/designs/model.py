"""A design's engine objects from its JSON forms, without a database.

The one JSON-to-objects step: :func:`app.designs.service.design_objects` builds a stored
design's objects with it, and the offline ``screen --criterion model`` its ``--design`` /
``--params`` files.
"""

from __future__ import annotations

from typing import Any

from engine.design import BearingDesign, ParameterError, design_from_json
from engine.dynamics import ModelParams, params_from_json

__all__ = ["ModelJsonError", "model_from_json"]


class ModelJsonError(ParameterError):
    """A :class:`engine.design.ParameterError` that also says which JSON form it is in.

    ``str()`` is the engine's ``"{key}: {message}"``; ``part`` is ``"design"`` or ``"params"``.
    """

    def __init__(self, part: str, exc: ParameterError) -> None:
        super().__init__(exc.key, exc.message)
        self.part = part


def model_from_json(
    design_json: dict[str, Any] | None, params_json: dict[str, Any] | None
) -> tuple[BearingDesign, ModelParams]:
    """The design and model parameters of their JSON forms (``simulate --design/--params``).

    Parameters
    ----------
    design_json : dict, optional
        ``engine.design.design_to_json``'s form (None or missing keys: Table 1).
    params_json : dict, optional
        ``engine.dynamics.params_to_json``'s form (None or missing keys: the defaults).

    Returns
    -------
    tuple
        ``engine.design.BearingDesign`` and ``engine.dynamics.ModelParams``.

    Raises
    ------
    ModelJsonError
        A key or value that cannot be used; the message names it, ``part`` the form.
    """
    try:
        design = design_from_json(design_json)
    except ParameterError as exc:
        raise ModelJsonError("design", exc) from None
    try:
        params = params_from_json(params_json, design)
    except ParameterError as exc:
        raise ModelJsonError("params", exc) from None
    return design, params
