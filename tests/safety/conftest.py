"""Fixtures for the safety tests (helpers live in tests.safety.helpers)."""

from typing import Any

import pytest

from resdob.core import ControlAffineModel
from tests.safety.helpers import MODELS


@pytest.fixture(params=sorted(MODELS))
def any_model(request: Any) -> ControlAffineModel:
    """Each real nominal model (Point, Car, F1/10) in turn."""
    return MODELS[request.param]
