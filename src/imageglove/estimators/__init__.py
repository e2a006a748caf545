"""One estimator per method, behind one small protocol (``base.Estimator``).

``ESTIMATORS`` is the registry: ``--method`` name → estimator class. ``pipeline.Tracker``
looks its method up here and has no other knowledge of it; ``cli.common.method_choices``
offers these names. A new method is a module of this package and one line below
(docs/architecture.md, "Adding an estimator").
"""

from __future__ import annotations

from imageglove.estimators.base import (
    DigitEstimate,
    Estimate,
    Estimator,
    EstimatorFactory,
    Method,
    Observations,
    Previous,
    TrackingPolicy,
    seen_confidence,
)
from imageglove.estimators.full import FullEstimator
from imageglove.estimators.thesis import THESIS_THUMB_DEG, ThesisEstimator

__all__ = [
    "DEFAULT_METHOD",
    "ESTIMATORS",
    "THESIS_THUMB_DEG",
    "DigitEstimate",
    "Estimate",
    "Estimator",
    "EstimatorFactory",
    "FullEstimator",
    "Method",
    "Observations",
    "Previous",
    "ThesisEstimator",
    "TrackingPolicy",
    "estimator_for",
    "method_names",
    "seen_confidence",
]

#: ``--method`` name → estimator. The order is the order ``--method`` lists them in.
ESTIMATORS: dict[str, EstimatorFactory] = {
    Method.THESIS.value: ThesisEstimator,
    Method.FULL.value: FullEstimator,
}

#: What ``TrackerOptions`` and ``--method`` choose when nothing is said.
DEFAULT_METHOD = Method.FULL


def method_names() -> list[str]:
    """The registered method names, the default last (``--method`` choices)."""
    names = [n for n in ESTIMATORS if n != DEFAULT_METHOD.value]
    return [*names, DEFAULT_METHOD.value]


def estimator_for(method: str) -> EstimatorFactory:
    """The estimator registered under ``method`` (a ``Method``, or the name of one).

    Raises
    ------
    ValueError
        For a name nothing is registered under, with the names that are.
    """
    try:
        return ESTIMATORS[str(getattr(method, "value", method))]
    except KeyError:
        raise ValueError(
            f"no estimator named {method!r}; choose from {', '.join(ESTIMATORS)}"
        ) from None
