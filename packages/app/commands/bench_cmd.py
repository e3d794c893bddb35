"""``resdob bench``: not built yet — see issue 10."""

from __future__ import annotations

import argparse
from typing import Any

from resdob.core import ResdobError

HELP = "(not built yet: issue 10) bench"


def configure(parser: argparse.ArgumentParser) -> None:
    """No options yet."""


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Refuse clearly until issue 10 lands."""
    raise ResdobError("'resdob bench' is not built yet (issue 10)")
