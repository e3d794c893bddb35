"""The car's method config: the shared safety options, and logs written before they were shared."""

from __future__ import annotations

import pytest

from resdob.core import InvalidInputError, config_from_dict, config_to_dict
from resdob.hil.harness import HarnessConfig
from resdob.hil.methods import MethodConfig, build_layer, method_config_from_dict
from resdob.learning import ResidualConfig
from resdob.methods import SafetyOptions, default_residual_config
from resdob.safety import CBFFilter

PERIOD_NS = HarnessConfig().period_ns  # 100 Hz

# What every log in ci/logs stores (the car's own option names before issue 14).
OLD = {
    "__class__": "MethodConfig",
    "method": "res-dob-cbf",
    "robot_radius": 0.2,
    "model_error": 0.5,
    "model_error_seed": 0,
    "alphas": [2.0, 2.0],
    "dob_a": 1.0,
    "dob_T_ms": 10.0,
    "l_t": 2.0,
    "theta": 2.0,
    "gamma_cap": 0.5,
    "residual_lr": 0.001,
    "residual_seed": 3,
    "v_max": 1.5,
}


def test_defaults_are_the_training_defaults_with_the_deadlock_escape_on():
    cfg = MethodConfig()
    assert cfg.safety.circulation and cfg.safety == SafetyOptions()
    assert cfg.residual == default_residual_config()


def test_logs_recorded_before_the_escape_replay_without_it():
    data = config_to_dict(MethodConfig(method="dob-cbf"))
    del data["safety"]["circulation"]
    assert not method_config_from_dict(data, PERIOD_NS).safety.circulation


def test_logs_recorded_before_the_wall_escape_replay_with_circles_only():
    """The CI logs are such logs: their recorded actions are the circles-only escape's."""
    assert MethodConfig().safety.circulation_walls  # the default now
    data = config_to_dict(MethodConfig(method="res-dob-cbf"))
    del data["safety"]["circulation_walls"]
    old = method_config_from_dict(data, PERIOD_NS).safety
    assert old.circulation and not old.circulation_walls
    flt = build_layer(MethodConfig(method="res-dob-cbf", safety=old), PERIOD_NS).filter
    assert isinstance(flt, CBFFilter) and flt.config.circulation is not None and not flt.config.circulation.walls


def test_new_configs_round_trip_through_the_log_metadata():
    cfg = MethodConfig(method="dob-cbf", safety=SafetyOptions(dob_theta=3.0))
    assert method_config_from_dict(config_to_dict(cfg), PERIOD_NS) == cfg


def test_old_logs_map_onto_the_shared_options_with_the_cars_former_defaults():
    cfg = method_config_from_dict(OLD, PERIOD_NS)
    assert cfg.safety == SafetyOptions(
        alphas=(2.0, 2.0),
        dob_l_t=2.0,
        dob_theta=2.0,
        dob_period_steps=1,
        dob_channels=(0, 1, 2, 3, 4, 5),
        circulation=False,
        circulation_walls=False,
    )
    assert cfg.residual == ResidualConfig(lr=0.001, seed=3)  # every row learnt, from every state entry
    assert (cfg.method, cfg.model_error, cfg.v_max) == ("res-dob-cbf", 0.5, 1.5)
    layer = build_layer(cfg, PERIOD_NS)
    assert layer.observer is not None and layer.observer.period_ns == PERIOD_NS  # type: ignore[attr-defined]
    assert bool(layer.observer.mask.all())  # type: ignore[attr-defined]


def test_old_dob_period_must_be_whole_control_periods():
    assert method_config_from_dict({**OLD, "dob_T_ms": 20.0}, PERIOD_NS).safety.dob_period_steps == 2
    with pytest.raises(InvalidInputError, match="whole number"):
        method_config_from_dict({**OLD, "dob_T_ms": 15.0}, PERIOD_NS)
    with pytest.raises(InvalidInputError, match="unknown config keys"):
        method_config_from_dict({**OLD, "dob_gain": 1.0}, PERIOD_NS)


def test_bad_car_settings_are_rejected():
    with pytest.raises(InvalidInputError):
        MethodConfig(method="sac")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError):
        MethodConfig(v_max=0.0)
    with pytest.raises(InvalidInputError):
        config_from_dict(MethodConfig, {"safety": {"dob_theta": -1.0}})


def test_a_modelled_lag_reaches_the_car_and_its_residual_learns_from_the_lagged_input():
    """``--safety-dob-input-lag-s`` on ``hil run``: the method carries the lag, and the on-car residual
    trainer's transitions hold the hold's mean of ū (the same arithmetic as the observer's)."""
    import numpy as np

    from resdob.hil.harness import ResidualTrainer
    from resdob.hil.methods import build_method

    cfg = MethodConfig(method="res-dob-cbf", safety=SafetyOptions(dob_input_lag_s=(0.05, 0.2)))
    method = build_method(cfg, 20_000_000)
    assert method.input_lag is not None and method.residual is not None
    assert build_method(MethodConfig(method="res-dob-cbf"), 20_000_000).input_lag is None
    trainer = ResidualTrainer(method.residual, every=3, batch=3, input_lag=method.input_lag)
    plain = ResidualTrainer(method.residual, every=3, batch=3)
    x = np.zeros(6)
    u = np.array([1.0, -1.0])
    batches = []
    for k in range(4):
        b = trainer.collect(k * 20_000_000, x, u if k else None)
        p = plain.collect(k * 20_000_000, x, u if k else None)
        if b is not None:
            batches.append((b, p))
    ((b, p),) = batches
    np.testing.assert_array_equal(p.u, np.tile(u, (3, 1)))
    u_bar = np.zeros(2)
    for row in b.u:
        mean, u_bar = method.input_lag.advance(u_bar, u, 0.02)
        np.testing.assert_allclose(row, mean)
    trainer.reset()
    trainer.collect(10**9, x, None)
    again = [trainer.collect(10**9 + k * 20_000_000, x, u) for k in (1, 2, 3)][-1]
    assert again is not None
    np.testing.assert_allclose(again.u[0], method.input_lag.advance(np.zeros(2), u, 0.02)[0])  # ū restarted at 0
