"""Shared helpers for the verification tests: where failing falsification cases are saved."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def cases_dir() -> Path:
    """Directory for replayable failing cases (``RESDOB_CASES_DIR``, default ``.hypothesis/resdob-cases``)."""
    return Path(os.environ.get("RESDOB_CASES_DIR", ".hypothesis/resdob-cases"))
