"""The five presets build the right safety layer from the real packages."""

from __future__ import annotations

import numpy as np
import pytest

from resdob.app.methods import METHOD_NAMES, SafetySettings, build_safety_layer, method_spec
from resdob.core import InvalidInputError, SafetyContext
from resdob.core.checks import check_safety_filter
from resdob.dynamics import PointNominal
from resdob.learning import MLPResidual, ResidualConfig
from tests.learning.toy_env import one_thread

MODEL = PointNominal()


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    one_thread()


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_layer_parts_match_the_preset(name):
    spec = method_spec(name)
    residual = MLPResidual(MODEL, ResidualConfig(rows=(0, 1, 2, 3)))
    layer = build_safety_layer(spec, model=MODEL, robot_radius=0.1, dt_s=0.02, residual=residual)
    assert (layer.filter is not None) == spec.filter
    assert (layer.observer is not None) == spec.observer
    if layer.filter is None:
        return
    cfg = layer.filter.config  # type: ignore[attr-defined]
    assert (cfg.use_dob, cfg.use_residual) == (spec.observer, spec.residual)
    assert (layer.filter.residual is residual) == spec.residual  # type: ignore[attr-defined]
    assert layer.filter.robust == spec.observer  # type: ignore[attr-defined]
    if layer.observer is not None:
        assert (layer.observer.residual is residual) == spec.residual  # type: ignore[attr-defined]
        assert np.isfinite(layer.observer.nominal_bound)  # type: ignore[attr-defined]
        assert layer.dob_channels == (0, 1, 2, 3)
    from resdob.core import Circle

    ctxs = [SafetyContext(), SafetyContext(specs=(Circle((0.5, 0.0), 0.2),))]
    states = [np.zeros(6), np.array([0.1, 0.0, 0.0, 0.5, 0.0, 0.0])]
    check_safety_filter(layer.filter, MODEL, ctxs, states)


def test_settings_validation():
    with pytest.raises(InvalidInputError):
        SafetySettings(alphas=())
    with pytest.raises(InvalidInputError):
        SafetySettings(dob_theta=-1.0)
    with pytest.raises(InvalidInputError):
        build_safety_layer(
            method_spec("dob-cbf"),
            model=MODEL,
            robot_radius=0.1,
            dt_s=0.02,
            residual=None,
            settings=SafetySettings(dob_channels=(7,)),
        )
