"""The paper's five method names, defined once for every package and the CLI."""

from __future__ import annotations

from typing import Literal, get_args

MethodName = Literal["ppo-lag", "cbf", "dob-cbf", "res-cbf", "res-dob-cbf"]
"""One of the paper's five methods (``--method``), in the paper's order."""

METHOD_NAMES: tuple[MethodName, ...] = get_args(MethodName)
"""The five names as a tuple, derived from :data:`MethodName` so the two cannot drift apart."""
