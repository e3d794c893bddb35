"""``resdob train``: not built yet — see issue 7."""

from __future__ import annotations

import argparse
from typing import Any

from resdob.core import ResdobError

HELP = "(not built yet: issue 7) train"


def configure(parser: argparse.ArgumentParser) -> None:
    """No options yet."""


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Refuse clearly until issue 7 lands."""
    raise ResdobError("'resdob train' is not built yet (issue 7)")
