"""System identification: exact on synthetic data, plausible on the plants."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from resdob.core import InvalidInputError, TransitionBatch
from resdob.dynamics import ROBOTS, CarNominal, F110Nominal, ModelError, PointNominal
from resdob.dynamics.sysid import (
    configure,
    excitation,
    identify,
    identify_from_transitions,
    main,
    nominal_rollout,
    physical_nominal,
    run,
)

TRUE = {
    "point": PointNominal(k_v1=1.3, k_v2=5.0, k_omega=2.0),
    "car": CarNominal(k_v1=8.0, k_v2=0.6, k_omega=4.0),
    "f110": F110Nominal(k_v1=0.9, k_v2=2.0, k_omega=2.5),
}


def _concat(a: TransitionBatch, b: TransitionBatch) -> TransitionBatch:
    return TransitionBatch(
        x=np.vstack([a.x, b.x]),
        u=np.vstack([a.u, b.u]),
        x_next=np.vstack([a.x_next, b.x_next]),
        dt_s=np.concatenate([a.dt_s, b.dt_s]),
    )


@pytest.mark.parametrize("robot", ROBOTS)
def test_recovers_synthetic_parameters_within_2_percent(robot: str) -> None:
    """Data from the nominal model itself, two sample periods mixed, 0.5 mm/s measurement noise."""
    truth = TRUE[robot]
    a = nominal_rollout(truth, excitation(robot, 400, 0.02, seed=1), 0.02)
    b = nominal_rollout(truth, excitation(robot, 200, 0.05, seed=2), 0.05, x0=a.x_next[-1])
    data = _concat(a, b)
    rng = np.random.default_rng(0)
    noisy = TransitionBatch(
        x=data.x + rng.normal(scale=5e-4, size=data.x.shape),
        u=data.u,
        x_next=data.x_next + rng.normal(scale=5e-4, size=data.x.shape),
        dt_s=data.dt_s,
    )
    fit = identify(robot, data=noisy)
    for name, value in truth.params().items():
        assert fit.params[name] == pytest.approx(value, rel=0.02), (name, fit.format())
    exact = identify_from_transitions(robot, data)
    # Exact up to the F1/10 yaw row's trapezoid integral of v_x.
    for name, value in truth.params().items():
        assert exact.params[name] == pytest.approx(value, rel=1e-4)


@pytest.mark.parametrize("robot", ROBOTS)
def test_plant_fit_is_plausible_and_matches_the_defaults(robot: str) -> None:
    fit = identify(robot, duration_s=60.0, dt_s=0.02, seed=0)
    physical = physical_nominal(robot)
    default = type(physical)()
    for name in physical.identified_params:
        # Close to the physics-derived value (lag and slip lower the effective gains) ...
        assert 0.2 * getattr(physical, name) < fit.params[name] < 1.2 * getattr(physical, name), fit.format()
        # ... and the models' defaults are this fit, rounded.
        assert getattr(default, name) == pytest.approx(fit.params[name], rel=0.01), fit.format()
    assert fit.rmse_v < 0.02 and fit.rmse_theta < 0.05
    # The paper applies its 50 % error to the fitted values.
    off = ModelError(0.5, seed=0).apply(fit.nominal)
    assert all(abs(getattr(off, n) / fit.params[n] - 1.0) == pytest.approx(0.5) for n in fit.params)


def test_unexciting_data_is_rejected() -> None:
    truth = TRUE["point"]
    cmds = np.tile([0.5, 0.0], (100, 1))
    with pytest.raises(InvalidInputError, match="yaw data"):
        identify("point", data=nominal_rollout(truth, cmds, 0.02))
    with pytest.raises(InvalidInputError, match="unknown robot"):
        identify("boat")
    with pytest.raises(InvalidInputError, match="at least 10"):
        identify("point", data=nominal_rollout(truth, excitation("point", 5, 0.02, 0), 0.02))


def test_cli_prints_the_fit(capsys) -> None:
    assert main(["point", "--duration-s", "10"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("point: k_v1=") and "k_omega=" in out
    parser = argparse.ArgumentParser()
    configure(parser)
    summary = run(parser.parse_args(["car", "--duration-s", "10", "--seed", "4"]))
    assert set(summary["fits"]["car"]) >= {"k_v1", "k_v2", "k_omega", "rmse_v", "rmse_theta", "samples"}
    with pytest.raises(InvalidInputError, match="boat"):
        run(parser.parse_args(["boat"]))
