"""The lot page's disposition card: plan, counts, decision, switching state, OC curve.

The numbers are those of ``GET /api/v1/lots/{code}/disposition``
(:func:`app.quality.service.disposition_view`); the OC curve is
:func:`app.reports.figures.oc_figure` of its ``oc_curve``.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from app.core.settings import Settings
from app.pages._parts import figure_card
from app.quality.service import disposition_view
from app.reports.figures import oc_figure
from engine import sampling

__all__ = ["DECISION_CLASSES", "lot_quality"]

DECISION_CLASSES = {"accept": "pass", "reject": "fail", "incomplete": "incomplete"}
"""The verdict colour a decision is shown in."""


def lot_quality(session: Session, code: str, settings: Settings) -> dict[str, Any]:
    """The disposition card's context.

    Parameters
    ----------
    session : Session
        A database session.
    code : str
        The lot code.
    settings : Settings
        The service's settings (the plans and the marginal rule).

    Returns
    -------
    dict
        The view of ``GET /api/v1/lots/{code}/disposition`` as a dict, with ``decision``
        (the stored one, else the proposed one), ``decision_class`` and ``oc_figure``.
    """
    view = disposition_view(session, code, settings).model_dump()
    stored = view["disposition"]
    decision = stored["decision"] if stored else view["proposed"]
    view["decision"] = decision
    view["decision_class"] = DECISION_CLASSES[decision]
    view["levels"] = list(sampling.LEVELS)
    view["aqls"] = list(sampling.AQLS)
    view["oc_figure"] = None
    if view["oc_curve"] is not None:
        view["oc_figure"] = figure_card(oc_figure(view["oc_curve"], view["plan"]), "fig-oc", 360)
    return view
