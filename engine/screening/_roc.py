"""ROC of the feature R on the reference bearings, and Youden's best threshold."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from engine._json import finite_json

__all__ = ["Roc", "roc_curve"]


@dataclass(frozen=True)
class Roc:
    """ROC of R on the reference bearings; positive = under-lubricated, "fail" = R < t.

    Attributes
    ----------
    thresholds, fpr, tpr : tuple of float
        The curve, thresholds ascending (geometric midpoints between sorted R values,
        plus one below and one above all), from (0, 0) to (1, 1).
    auc : float
        Area under the curve (trapezoids).
    best_threshold : float
        Maximum Youden's J = TPR - FPR (ties: the one nearest the default threshold).
    best_j : float
    best_false_positive_rate, best_true_positive_rate : float
        The curve's point at the best threshold.
    default_threshold : float
    default_tpr, default_fpr : float
        TPR and FPR at the default threshold.
    n_nominal, n_under_lubricated : int
    """

    thresholds: tuple[float, ...]
    fpr: tuple[float, ...]
    tpr: tuple[float, ...]
    auc: float
    best_threshold: float
    best_j: float
    best_false_positive_rate: float
    best_true_positive_rate: float
    default_threshold: float
    default_tpr: float
    default_fpr: float
    n_nominal: int
    n_under_lubricated: int

    def to_json(self) -> dict[str, object]:
        """JSON dict of the curve and its best threshold."""
        return finite_json(
            {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}
        )


def roc_curve(
    nominal_r: Sequence[float], under_r: Sequence[float], default_threshold: float = 1.0
) -> Roc:
    """ROC curve and Youden's best threshold for R (a bearing fails when R < t).

    Parameters
    ----------
    nominal_r : sequence of float
        R of nominal references (negatives).
    under_r : sequence of float
        R of under-lubricated references (positives).
    default_threshold : float
        The threshold in force, reported with its TPR and FPR.

    Returns
    -------
    Roc

    Examples
    --------
    Nominal R all above the under-lubricated ones: a perfect separation.

    >>> roc = roc_curve([1.2, 1.3, 1.1], [0.8, 0.9])
    >>> roc.auc, roc.best_j, round(roc.best_threshold, 3)
    (1.0, 1.0, 0.995)
    """
    neg = np.asarray(nominal_r, dtype=float)
    pos = np.asarray(under_r, dtype=float)
    if neg.size == 0 or pos.size == 0:
        raise ValueError("a ROC curve needs R of both nominal and under-lubricated references")
    values = np.unique(np.concatenate([neg, pos]))
    values = values[values > 0]
    mids = np.sqrt(values[:-1] * values[1:])  # geometric midpoints: R is a ratio
    t = np.concatenate([[values[0] / 1.1], mids, [values[-1] * 1.1]])
    tpr = np.array([np.mean(pos < x) for x in t])  # Youden 1950: J = sensitivity + specificity - 1
    fpr = np.array([np.mean(neg < x) for x in t])
    j = tpr - fpr
    ties = np.flatnonzero(j == j.max())
    best = int(ties[np.argmin(np.abs(np.log(t[ties] / default_threshold)))])
    auc = float(np.sum(np.diff(fpr) * 0.5 * (tpr[1:] + tpr[:-1])))
    return Roc(
        thresholds=tuple(float(x) for x in t),
        fpr=tuple(float(x) for x in fpr),
        tpr=tuple(float(x) for x in tpr),
        auc=auc,
        best_threshold=float(t[best]),
        best_j=float(j[best]),
        best_false_positive_rate=float(fpr[best]),
        best_true_positive_rate=float(tpr[best]),
        default_threshold=float(default_threshold),
        default_tpr=float(np.mean(pos < default_threshold)),
        default_fpr=float(np.mean(neg < default_threshold)),
        n_nominal=int(neg.size),
        n_under_lubricated=int(pos.size),
    )
