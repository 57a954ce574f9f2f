"""The shared shape of a verification case: named checks of a computed quantity against an expected one.

Every case in :mod:`warpdem.verification` is a function ``case(device: str) -> list[Check]``. The
same functions back ``warpdem verify`` and the pytest suite, so a case that passes in one passes in
the other.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class Check:
    """One compared quantity of a verification case.

    Attributes:
        case: the case's fixed name (e.g. ``"impact-duration"``).
        quantity: what was compared, with its unit (e.g. ``"contact time [s]"``).
        expected: the closed-form or reference value.
        got: the value the engine produced.
        rel_error: ``|got - expected| / |expected|`` (absolute error when ``expected == 0``).
        tolerance: the largest ``rel_error`` that passes.
        passed: whether ``rel_error <= tolerance`` (or a boolean condition held, see :func:`check_true`).
    """

    case: str
    quantity: str
    expected: float
    got: float
    rel_error: float
    tolerance: float
    passed: bool

    def as_dict(self) -> dict:
        return asdict(self)


def relative_error(got: float, expected: float) -> float:
    """Relative error, falling back to the absolute error when the expected value is zero."""
    if not math.isfinite(got):
        return math.inf
    if expected == 0.0:
        return abs(got)
    return abs(got - expected) / abs(expected)


def check_close(case: str, quantity: str, expected: float, got: float, tolerance: float) -> Check:
    """A check that passes when ``got`` is within ``tolerance`` (relative) of ``expected``."""
    err = relative_error(float(got), float(expected))
    return Check(case, quantity, float(expected), float(got), err, float(tolerance), bool(err <= tolerance))


def check_below(case: str, quantity: str, limit: float, got: float) -> Check:
    """A check that passes when ``got`` (an error measure, >= 0) is at most ``limit``.

    ``expected`` is reported as 0 and ``rel_error`` as ``got`` itself, so the table reads
    "expected 0, got 3e-5, tolerance 1e-3".
    """
    got = float(got)
    return Check(
        case, quantity, 0.0, got, abs(got), float(limit), bool(math.isfinite(got) and abs(got) <= limit)
    )


def check_true(case: str, quantity: str, condition: bool, got: float = math.nan) -> Check:
    """A yes/no check (e.g. "the clump slid"); ``expected`` 1, ``got`` 1 or 0 unless a value is given."""
    value = float(bool(condition)) if math.isnan(got) else float(got)
    return Check(case, quantity, 1.0, value, 0.0 if condition else 1.0, 0.0, bool(condition))
