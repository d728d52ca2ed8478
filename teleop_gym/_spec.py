# Objects built from {"type": ..., **params} specs (delay profiles, losses, faults).
"""One builder for the spec dicts of :mod:`teleop_gym.channel` and :mod:`teleop_gym.faults`
(the numbers in them are checked by :mod:`teleop_gym.checks`)."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["build"]


def build(kind: str, factory: Callable[..., Any], params: Mapping[str, Any], context: str = ""):
    """``factory(**params)``, refusing unknown and missing keys with a ``ValueError`` that
    names them, the spec's ``kind`` and the keys it takes.

    ``context`` (e.g. ``"faults[2]"``) prefixes every message and, when given, the factory's
    own ``ValueError`` too; without it that error passes unchanged.
    """
    where = f"{context}: " if context else ""
    parameters = inspect.signature(factory).parameters
    allowed = list(parameters)
    unknown = sorted(set(params) - set(allowed), key=str)
    if unknown:
        raise ValueError(
            f"{where}unknown key(s) {unknown} for {kind!r}, expected some of {allowed}"
        )
    missing = [
        name
        for name, p in parameters.items()
        if p.default is inspect.Parameter.empty
        and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
        and name not in params
    ]
    if missing:
        raise ValueError(f"{where}{kind!r} needs key(s) {missing}")
    try:
        return factory(**params)
    except TypeError as err:
        raise ValueError(f"{where}invalid parameters for {kind!r}: {err}") from None
    except ValueError as err:
        if not context:
            raise
        raise ValueError(f"{context} ({kind!r}): {err}") from None
