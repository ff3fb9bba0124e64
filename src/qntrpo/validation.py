"""Range rules of numeric settings, declared once as dataclass field metadata and checked by one function.

A rule is a metadata key: ``min`` (an integer ≥ min, and ≤ ``max`` where one is given, a size beyond
which a run could not allocate its arrays, with ``max_reason`` saying so), ``positive`` (> 0), ``nonneg``
(≥ 0), ``unit`` ([0, 1]), ``open_unit`` ((0, 1)), ``fraction`` ((0, 1]) or ``above`` (> the value). The
solver's options (:class:`qntrpo.optim.QNTRMOptions`, :class:`qntrpo.algos.trpo.TRPOStepOptions`) declare the
rules of their fields; the training configs borrow them for the fields that feed a solver, so each rule
lives in one place.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

RULES = ("min", "positive", "nonneg", "unit", "open_unit", "fraction", "above")


def range_problem(name: str, value: Any, meta: Mapping[str, Any]) -> str | None:
    """What is wrong with ``value`` for a field ``name`` with rules ``meta``, or None if nothing is.

    The text starts with ``name`` and ends with the value given, e.g. ``max_radius must be > 0, got -1.0``.
    """
    if not any(rule in meta for rule in RULES):
        return None
    if "min" in meta:
        if isinstance(value, bool) or not isinstance(value, int):
            return f"{name} must be an integer, got {value!r}"
        if value < meta["min"]:
            return f"{name} must be ≥ {meta['min']}, got {value}"
        if value > meta.get("max", value):
            reason = f" ({meta['max_reason']})" if "max_reason" in meta else ""
            return f"{name} must be ≤ {meta['max']}{reason}, got {value}"
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"{name} must be a number, got {value!r}"
    if not math.isfinite(value):
        return f"{name} must be finite, got {value!r}"
    checks = [
        ("positive", value > 0, "> 0"),
        ("nonneg", value >= 0, "≥ 0"),
        ("unit", 0 <= value <= 1, "in [0, 1]"),
        ("open_unit", 0 < value < 1, "in (0, 1)"),
        ("fraction", 0 < value <= 1, "in (0, 1]"),
        ("above", value > meta.get("above", -math.inf), f"> {meta.get('above')}"),
    ]
    for rule, ok, text in checks:
        if rule in meta and not ok:
            return f"{name} must be {text}, got {value}"
    return None
