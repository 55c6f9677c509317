"""Exceptions raised by the policy layer.

Every error is a :class:`PolicyError`, which is also a :class:`ValueError`, so callers that only
know "bad input" can catch ``ValueError``.  Messages name the offending field, what was found and
what would have worked.
"""

from __future__ import annotations


class PolicyError(ValueError):
    """Base class of all policy-layer errors (bad shapes, too little data, bad settings)."""


class InsufficientDataError(PolicyError):
    """Raised when there is too little data for a fit (e.g. fewer samples than components)."""


class ReferenceRejected(PolicyError):
    """Raised when a generated reference violates a safety bound.

    Attributes
    ----------
    bound : str
        Name of the violated bound, e.g. ``"max_speed"``.
    value : float
        The worst value found, in the bound's unit.
    limit : float
        The configured limit, in the same unit.
    update : PolicyUpdate or None
        When raised by ``update_policy``: everything the update computed (preference model,
        via-points, skill sample) with the rejected reference, so a caller can keep the
        preference model while falling back to its previous reference.
    """

    def __init__(self, bound: str, value: float, limit: float, detail: str = "") -> None:
        self.update: object | None = None
        self.bound = bound
        self.value = float(value)
        self.limit = float(limit)
        suffix = f" ({detail})" if detail else ""
        found, limit_text = _distinct(self.value, self.limit)
        super().__init__(
            f"reference rejected: {bound} bound violated, found {found} "
            f"but the limit is {limit_text}{suffix}"
        )


def _distinct(value: float, limit: float) -> tuple[str, str]:
    """Both numbers with 6 significant digits, or as many more as it takes to tell them apart
    (a value a hair above its limit must not read "found 0.6 but the limit is 0.6")."""
    for digits in range(6, 18):
        a, b = f"{value:.{digits}g}", f"{limit:.{digits}g}"
        if a != b or value == limit:
            return a, b
    return repr(value), repr(limit)
