"""The online residual model: contract, targets, learning a known model error."""

from __future__ import annotations

import numpy as np
import pytest

from resdob.core import InvalidInputError, ResidualModel, TransitionBatch
from resdob.core.checks import check_residual
from resdob.learning import MLPResidual, ResidualConfig, observed_derivative, residual_target, wrap_angle
from tests.core.toys import Unicycle

NOMINAL = Unicycle()
DT = 0.02


def true_delta(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The synthetic model error: lateral drift, a 50 % speed-gain error and a turn-rate error."""
    th, v = x[:, 2], x[:, 3]
    df = np.stack([-0.3 * v * np.sin(th), 0.3 * v * np.cos(th), 0.2 * np.sin(th), 0.5 * NOMINAL.k_v * v], axis=1)
    dg = np.zeros((len(x), 4, 2))
    dg[:, 2, 1] = -0.5 * NOMINAL.k_w
    dg[:, 3, 0] = -0.5 * NOMINAL.k_v
    return df, dg


def sample(rng: np.random.Generator, b: int) -> TransitionBatch:
    x = np.column_stack([rng.uniform(-1.5, 1.5, (b, 2)), rng.uniform(-np.pi, np.pi, b), rng.uniform(-1, 1, b)])
    u = rng.uniform(-1, 1, (b, 2))
    df, dg = true_delta(x)
    xdot = NOMINAL.f(x) + np.einsum("bij,bj->bi", NOMINAL.g(x), u) + df + np.einsum("bij,bj->bi", dg, u)
    x_next = x + DT * xdot
    x_next[:, 2] = wrap_angle(x_next[:, 2])
    return TransitionBatch(x=x, u=u, x_next=x_next, dt_s=np.full(b, DT))


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_conforms_to_core_contract(backend):
    res = MLPResidual(NOMINAL, ResidualConfig(seed=1, backend=backend))
    assert isinstance(res, ResidualModel)
    check_residual(res, 4, 2)


def test_wrap_and_observed_derivative_cross_pi():
    np.testing.assert_allclose(wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi, 0.5])), [np.pi, np.pi, np.pi, 0.5])
    x = np.array([[0.0, 0.0, np.pi - 0.01, 0.0]])
    xn = np.array([[0.0, 0.0, -np.pi + 0.01, 0.0]])
    d = observed_derivative(x, xn, np.array([0.1]), (2,))
    np.testing.assert_allclose(d[0], [0, 0, 0.2, 0], atol=1e-12)


def test_target_is_the_model_error_exactly_for_euler_data():
    batch = sample(np.random.default_rng(0), 64)
    df, dg = true_delta(np.asarray(batch.x))
    np.testing.assert_allclose(residual_target(NOMINAL, batch), df + np.einsum("bij,bj->bi", dg, batch.u), atol=1e-9)


def test_learns_a_known_model_error_tenfold():
    rng = np.random.default_rng(0)
    res = MLPResidual(NOMINAL, ResidualConfig(hidden=(32, 32), lr=5e-3, batch_size=128, window=2048, seed=0))
    held_out = sample(np.random.default_rng(123), 512)
    before = res.error(held_out)
    for _ in range(600):
        res.update(sample(rng, 8))
    after = res.error(held_out)
    assert after < before / 10.0, (before, after)
    # the split into Δf and Δg is right too, not only their sum
    df, dg = true_delta(np.asarray(held_out.x))
    pf, pg = res.predict(held_out.x)
    assert np.mean((pf - df) ** 2) < np.mean(df**2) / 10
    assert np.mean((pg - dg) ** 2) < np.mean(dg**2) / 10


def test_plain_sgd_rule_reduces_error():
    rng = np.random.default_rng(2)
    res = MLPResidual(NOMINAL, ResidualConfig(optimizer="sgd", lr=0.05, seed=0))
    held_out = sample(np.random.default_rng(5), 256)
    before = res.error(held_out)
    for _ in range(400):
        res.update(sample(rng, 16))
    assert res.error(held_out) < 0.5 * before


def test_row_mask_keeps_unlearnt_rows_zero():
    res = MLPResidual(NOMINAL, ResidualConfig(rows=(3,), seed=0))
    rng = np.random.default_rng(3)
    for _ in range(50):
        res.update(sample(rng, 16))
    xb = np.asarray(sample(rng, 5).x)
    df, dg = res.predict(xb)
    assert np.all(df[:, :3] == 0) and np.all(dg[:, :3] == 0)
    assert np.any(df[:, 3] != 0)


def test_numpy_inference_matches_torch_and_jacobians_match_fd():
    import torch

    res = MLPResidual(NOMINAL, ResidualConfig(seed=4, backend="torch"))
    rng = np.random.default_rng(4)
    for _ in range(30):
        res.update(sample(rng, 16))
    x = np.array([0.3, -0.2, 2.5, 0.4])
    with torch.no_grad():
        out = res.net(torch.from_numpy(res._features(x))).numpy()[0]
    df, dg = res.predict(x)
    np.testing.assert_allclose(df, out[:4], atol=1e-12)
    np.testing.assert_allclose(dg, out[4:].reshape(4, 2), atol=1e-12)
    jf, jg = res.jacobians(x)
    np.testing.assert_array_equal(res.jac_delta_f(x), jf)
    np.testing.assert_allclose(res.jac_delta_g(np.stack([x, x]))[1], jg, atol=1e-15)
    eps = 1e-6
    for k in range(4):
        e = np.zeros(4)
        e[k] = eps
        np.testing.assert_allclose(jf[:, k], (res.delta_f(x + e) - res.delta_f(x - e)) / (2 * eps), atol=1e-6)
        np.testing.assert_allclose(jg[:, :, k], (res.delta_g(x + e) - res.delta_g(x - e)) / (2 * eps), atol=1e-6)


def test_drops_implausible_transitions_and_rejects_bad_input():
    res = MLPResidual(NOMINAL, ResidualConfig(max_target=50.0))
    b = sample(np.random.default_rng(0), 4)
    xn = np.asarray(b.x_next).copy()
    xn[0, 0] += 10.0  # a teleport (reset) between the two states
    res.update(TransitionBatch(x=b.x, u=b.u, x_next=xn, dt_s=b.dt_s))
    assert res.dropped == 1
    with pytest.raises(InvalidInputError):
        res.delta_f(np.full(4, np.nan))
    with pytest.raises(InvalidInputError):
        res.delta_f(np.zeros(3))
    with pytest.raises(InvalidInputError):
        ResidualConfig(rows=(1, 1))
    with pytest.raises(InvalidInputError):
        MLPResidual(NOMINAL, ResidualConfig(rows=(7,)))


def test_state_dict_round_trip_continues_identically():
    a = MLPResidual(NOMINAL, ResidualConfig(seed=0))
    rng = np.random.default_rng(0)
    for _ in range(10):
        a.update(sample(rng, 8))
    b = MLPResidual(NOMINAL, ResidualConfig(seed=9))
    b.load_state_dict(a.state_dict())
    batches = [sample(rng, 8) for _ in range(5)]
    la = [a.update(x) for x in batches]
    lb = [b.update(x) for x in batches]
    assert la == lb
    x = np.asarray(batches[0].x)
    np.testing.assert_array_equal(a.delta_g(x), b.delta_g(x))


@pytest.mark.parametrize("optimizer", ["adam", "sgd"])
def test_numpy_backend_matches_torch_autograd(optimizer):
    """The fast hand-written update is the torch update: same loss, clipping and optimiser step."""
    cfg = {"optimizer": optimizer, "lr": 0.01, "seed": 3, "grad_clip": 0.5, "batch_size": 16}
    a = MLPResidual(NOMINAL, ResidualConfig(backend="numpy", **cfg))
    b = MLPResidual(NOMINAL, ResidualConfig(backend="torch", **cfg))
    rng = np.random.default_rng(0)
    for _ in range(25):
        batch = sample(rng, 8)
        assert a.update(batch) == pytest.approx(b.update(batch), rel=1e-9, abs=1e-12)
    for wa, wb in zip(a._params(), b._params()):
        np.testing.assert_allclose(wa, wb, rtol=1e-9, atol=1e-12)
    x = np.asarray(sample(rng, 4).x)
    np.testing.assert_allclose(a.delta_g(x), b.delta_g(x), atol=1e-10)
