"""Fixtures for the core tests."""

import pytest

from tests.core.toys import Unicycle


@pytest.fixture
def unicycle() -> Unicycle:
    return Unicycle()
