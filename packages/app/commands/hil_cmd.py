"""``resdob hil``: not built yet — see issue 8."""

from __future__ import annotations

import argparse
from typing import Any

from resdob.core import ResdobError

HELP = "(not built yet: issue 8) hil"


def configure(parser: argparse.ArgumentParser) -> None:
    """No options yet."""


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Refuse clearly until issue 8 lands."""
    raise ResdobError("'resdob hil' is not built yet (issue 8)")
