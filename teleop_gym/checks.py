# The one set of input checks: every module validates a user's value through these.
"""Validators shared by the whole package, in one error dialect.

Each returns the value in its canonical type or raises ``ValueError`` with the message
``"<name> must be <what is expected>, actual value: <value!r>"``, so a user always learns
which value was wrong and what was expected. ``name`` is what the user wrote (a keyword, a
spec key such as ``faults[2].duration``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

__all__ = [
    "boolean",
    "broadcast_vector",
    "choice",
    "count",
    "declared_bound",
    "finite",
    "finite_array",
    "keys",
    "nonnegative",
    "nonnegative_vector",
    "positive",
    "positive_vector",
    "probability",
    "rate_bound",
    "vector",
]


def _fail(name: str, expected: str, value: Any) -> ValueError:
    return ValueError(f"{name} must be {expected}, actual value: {value!r}")


def finite(name: str, value: Any) -> float:
    """``value`` as a float: a finite real number (bools and strings refused, numpy scalars
    accepted)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise _fail(name, "a finite number", value)
    number = float(value)
    if not math.isfinite(number):
        raise _fail(name, "a finite number", value)
    return number


def positive(name: str, value: Any, unit: str = "") -> float:
    """A finite number > 0 (``unit`` names it in the message)."""
    number = finite(name, value)
    if not number > 0:
        raise _fail(name, f"> 0{' ' + unit if unit else ''}", value)
    return number


def nonnegative(name: str, value: Any, unit: str = "") -> float:
    """A finite number >= 0."""
    number = finite(name, value)
    if not number >= 0:
        raise _fail(name, f">= 0{' ' + unit if unit else ''}", value)
    return number


def probability(name: str, value: Any, upper_closed: bool = False) -> float:
    """A number in [0, 1) (``upper_closed``: [0, 1])."""
    number = finite(name, value)
    ok = 0 <= number <= 1 if upper_closed else 0 <= number < 1
    if not ok:
        raise _fail(name, "in [0, 1]" if upper_closed else "in [0, 1)", value)
    return number


def vector(name: str, value: Any, size: int = 2, unit: str = "") -> np.ndarray:
    """``size`` finite numbers as a float array of shape ``(size,)``."""
    what = f"{size} finite numbers{' (' + unit + ')' if unit else ''}"
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _fail(name, what, value) from None
    if array.shape != (size,) or not np.all(np.isfinite(array)):
        raise _fail(name, what, value)
    return array


def boolean(name: str, value: Any) -> bool:
    """True or False (numpy bools accepted; 0 / 1 and strings refused)."""
    if not isinstance(value, (bool, np.bool_)):
        raise _fail(name, "True or False", value)
    return bool(value)


def choice(name: str, value: Any, options: Iterable[Any]) -> Any:
    """One of ``options``."""
    options = tuple(options)
    if not isinstance(value, type(options[0])) or value not in options:
        raise _fail(name, f"one of {list(options)}", value)
    return value


def keys(name: str, mapping: Any, known: Iterable[str]) -> Mapping:
    """A mapping whose keys are all among ``known``."""
    known = list(known)
    if not isinstance(mapping, Mapping):
        raise _fail(name, f"a dict with keys among {known}", mapping)
    unknown = sorted(set(mapping) - set(known), key=str)
    if unknown:
        raise ValueError(f"unknown {name} key(s) {unknown}, expected some of {known}")
    return mapping


def rate_bound(name: str, value: Any) -> float:
    """A bound ``T+`` on ``|dT/dt|`` (s/s): a number in [0, 1) (Assumption 1, eq (3): a delay
    that grows at rate 1 or more would let packets arrive out of order or never)."""
    number = nonnegative(name, value, "s/s")
    if not number < 1:
        raise _fail(name, "< 1 s/s (Assumption 1: |dT/dt| < 1, else packets reorder)", value)
    return number


def declared_bound(name: str, value: Any, own: float, tolerance: float = 0.0) -> float:
    """A declared bound: ``own`` (the bound an object has by construction) when ``value`` is
    None, else a finite number not below ``own - tolerance``."""
    if value is None:
        return own
    number = finite(name, value)
    if number < own - tolerance:
        raise _fail(name, f"at least its own bound {own!r} (declaring only widens it)", value)
    return number


def count(name: str, value: Any, minimum: int = 1) -> int:
    """An integer >= ``minimum`` (bools and floats refused, numpy integers accepted)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise _fail(name, f"an integer >= {minimum}", value)
    if value < minimum:
        raise _fail(name, f"an integer >= {minimum}", value)
    return int(value)


def finite_array(name: str, value: Any, unit: str = "") -> np.ndarray:
    """A number or a 1-D array of finite numbers, as a new float array (0-d or 1-D)."""
    what = f"a number or a 1-D array of finite numbers{' (' + unit + ')' if unit else ''}"
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise _fail(name, what, value) from None
    if array.ndim > 1 or not np.all(np.isfinite(array)):
        raise _fail(name, what, value)
    return array


def _entries(name: str, value: Any, size: int, unit: str, broadcast: bool, sign: str):
    what = f"{'a number or ' if broadcast else ''}{size} finite numbers{sign}"
    what += f" ({unit})" if unit else ""
    try:
        array = np.asarray(value, dtype=float)
        if broadcast:
            array = np.broadcast_to(array, (size,)).copy()
    except (TypeError, ValueError):
        raise _fail(name, what, value) from None
    ok = array.shape == (size,) and np.all(np.isfinite(array))
    if ok and sign == " > 0":
        ok = np.all(array > 0)
    elif ok and sign == " >= 0":
        ok = np.all(array >= 0)
    if not ok:
        raise _fail(name, what, value)
    return array


def broadcast_vector(name: str, value: Any, size: int = 2, unit: str = "") -> np.ndarray:
    """A number (the same for every entry) or ``size`` finite numbers, as a new float array of
    shape ``(size,)`` (one entry per joint, say)."""
    return _entries(name, value, size, unit, True, "")


def positive_vector(
    name: str, value: Any, size: int = 2, unit: str = "", broadcast: bool = False
) -> np.ndarray:
    """``size`` finite numbers, each > 0, as a float array of shape ``(size,)``
    (``broadcast``: one number for all of them is accepted too)."""
    return _entries(name, value, size, unit, broadcast, " > 0")


def nonnegative_vector(
    name: str, value: Any, size: int = 2, unit: str = "", broadcast: bool = False
) -> np.ndarray:
    """``size`` finite numbers, each >= 0, as a float array of shape ``(size,)``
    (``broadcast``: one number for all of them is accepted too)."""
    return _entries(name, value, size, unit, broadcast, " >= 0")
