"""The paper's five methods as :class:`FilterConfig` presets of the one filter.

=============== ======= ======= ============
name            CBF     DOB     residual
=============== ======= ======= ============
``ppo-lag``     off     off     off
``cbf``         on      off     off
``dob-cbf``     on      on      off
``res-cbf``     on      off     on
``res-dob-cbf`` on      on      on
=============== ======= ======= ============
"""

from __future__ import annotations

import dataclasses
from typing import Any

from resdob.core import METHOD_NAMES, InvalidInputError
from resdob.safety.config import FilterConfig

__all__ = ["METHODS", "method_preset"]

METHODS = METHOD_NAMES
"""The paper's five methods, in its order."""

_PRESETS: dict[str, dict[str, Any]] = {
    "ppo-lag": {"use_cbf": False, "use_dob": False, "use_residual": False},
    "cbf": {"use_cbf": True, "use_dob": False, "use_residual": False},
    "dob-cbf": {"use_cbf": True, "use_dob": True, "use_residual": False},
    "res-cbf": {"use_cbf": True, "use_dob": False, "use_residual": True},
    "res-dob-cbf": {"use_cbf": True, "use_dob": True, "use_residual": True},
}


def method_preset(name: str, base: FilterConfig | None = None, **overrides: Any) -> FilterConfig:
    """The :class:`FilterConfig` of one of the paper's methods (see :data:`METHODS`).

    Args:
        name: ``"ppo-lag"``, ``"cbf"``, ``"dob-cbf"``, ``"res-cbf"`` or ``"res-dob-cbf"``.
        base: Config whose other fields (gains, weights, …) to keep; default ``FilterConfig()``.
        overrides: Further fields to set.
    """
    if name not in _PRESETS:
        raise InvalidInputError(f"unknown method {name!r}; known: {', '.join(METHODS)}")
    return dataclasses.replace(base or FilterConfig(), **_PRESETS[name], **overrides)
