"""``resdob verify``: not built yet — see issue 9."""

from __future__ import annotations

import argparse
from typing import Any

from resdob.core import ResdobError

HELP = "(not built yet: issue 9) verify"


def configure(parser: argparse.ArgumentParser) -> None:
    """No options yet."""


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Refuse clearly until issue 9 lands."""
    raise ResdobError("'resdob verify' is not built yet (issue 9)")
