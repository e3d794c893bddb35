"""Learning tests: one thread for torch and numpy's BLAS (tiny matrices; see resdob.app.threads)."""

from __future__ import annotations

import pytest
import torch

from resdob.app.threads import limit_blas_threads


@pytest.fixture(autouse=True, scope="session")
def _one_thread():
    torch.set_num_threads(1)
    limit_blas_threads(1)
