"""One JSON encoding of non-finite numbers for summaries, bench files and MCAP logs.

JSON has no ``inf`` or ``NaN``; Python's ``json`` would write the non-standard
tokens ``Infinity``/``NaN`` that other readers reject. Every file resdob writes
instead spells them as the strings ``"inf"``, ``"-inf"`` and ``"nan"``, which
keeps an infinite bound distinguishable from a missing value. :func:`json_float`
reads them back, and also reads the ``null`` that older summaries wrote for any
non-finite number (as ``nan``: which one it was is lost).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from resdob.core.types import InvalidInputError

_NON_FINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


def _float(value: float) -> float | str:
    if math.isfinite(value):
        return value
    return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")


def to_jsonable(obj: Any) -> Any:
    """A JSON-ready copy of ``obj``: numpy arrays and scalars become lists and numbers,
    non-finite floats the strings ``"inf"``/``"-inf"``/``"nan"``, mapping keys strings,
    and any other object its ``str``."""
    if isinstance(obj, bool | int | str) or obj is None:
        return obj
    if isinstance(obj, float):
        return _float(obj)
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    return str(obj)


def dumps(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`to_jsonable` (strict JSON: ``allow_nan=False``)."""
    return json.dumps(to_jsonable(obj), allow_nan=False, **kwargs)


def json_float(value: Any) -> float:
    """A number read from resdob JSON: a number, ``"inf"``/``"-inf"``/``"nan"``, or ``null`` (→ ``nan``).

    Raises:
        InvalidInputError: Any other string or type.
    """
    if value is None:
        return math.nan
    if isinstance(value, str):
        try:
            return _NON_FINITE[value]
        except KeyError:
            raise InvalidInputError(f"not a number: {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidInputError(f"not a number: {value!r}")
    return float(value)
