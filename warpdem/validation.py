"""Input checks whose messages name the item, the value and the allowed range."""

from __future__ import annotations

import math

import numpy as np


class ValidationError(ValueError):
    """Bad input to a builder, material or solver option (a ``ValueError``)."""


def require_finite(name: str, value) -> None:
    """Every entry of ``value`` must be a finite number."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValidationError(f"{name} = {value!r} is not finite; it must be a finite number")


def require_range(
    name: str,
    value: float,
    low: float | None = None,
    high: float | None = None,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
) -> None:
    """``value`` must be finite and inside [low, high] (brackets per the inclusive flags)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"{name} = {value!r} is not a number") from None
    lo_br = "[" if low_inclusive and low is not None else "("
    hi_br = "]" if high_inclusive and high is not None else ")"
    allowed = f"{lo_br}{low if low is not None else '-inf'}, {high if high is not None else 'inf'}{hi_br}"
    bad = not math.isfinite(v)
    if low is not None and (v < low or (v == low and not low_inclusive)):
        bad = True
    if high is not None and (v > high or (v == high and not high_inclusive)):
        bad = True
    if bad:
        raise ValidationError(f"{name} = {value!r} is out of range; allowed: {allowed}")


def require_vector(name: str, value, length: int = 3) -> np.ndarray:
    """A finite vector of ``length`` components, returned as float64."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (length,):
        raise ValidationError(f"{name} = {value!r} must be a vector of {length} numbers (shape ({length},))")
    if not np.all(np.isfinite(arr)):
        raise ValidationError(f"{name} = {value!r} is not finite; all {length} components must be finite")
    return arr
