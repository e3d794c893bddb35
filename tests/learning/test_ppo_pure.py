"""The pure pieces of PPO-Lagrangian against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from resdob.core import InvalidInputError
from resdob.learning import (
    LagrangeConfig,
    LagrangeMultiplier,
    RolloutBuffer,
    approx_kl,
    clipped_surrogate_loss,
    gae,
    gaussian_log_prob,
    lagrange_step,
    normalise,
    penalised_advantage,
    value_loss,
)


def test_gae_hand_computed_three_steps():
    # γ = 0.5, λ = 0.5, one episode of 3 steps, truncated at the end with V(final) = 4.
    r = np.array([1.0, 2.0, 3.0])
    v = np.array([0.5, 1.0, 1.5])
    nv = np.array([1.0, 1.5, 4.0])
    term = np.zeros(3)
    end = np.array([0.0, 0.0, 1.0])
    adv, ret = gae(r, v, nv, term, end, gamma=0.5, lam=0.5)
    # δ = r + γ·V' − V = [1 + .5 − .5, 2 + .75 − 1, 3 + 2 − 1.5] = [1, 1.75, 3.5]
    # A2 = 3.5; A1 = 1.75 + .25·3.5 = 2.625; A0 = 1 + .25·2.625 = 1.65625
    np.testing.assert_allclose(adv, [1.65625, 2.625, 3.5])
    np.testing.assert_allclose(ret, adv + v)


def test_gae_terminal_masks_bootstrap_and_cuts_recursion():
    r = np.array([[1.0], [1.0], [1.0]])
    v = np.array([[2.0], [2.0], [2.0]])
    nv = np.array([[2.0], [99.0], [2.0]])  # 99 must be ignored: step 1 terminated
    term = np.array([[0.0], [1.0], [0.0]])
    end = np.array([[0.0], [1.0], [1.0]])
    adv, _ = gae(r, v, nv, term, end, gamma=1.0, lam=1.0)
    # δ = [1 + 2 − 2, 1 + 0 − 2, 1 + 2 − 2] = [1, −1, 1]; A1 = −1 (cut), A0 = 1 − 1 = 0, A2 = 1
    np.testing.assert_allclose(adv[:, 0], [0.0, -1.0, 1.0])


def test_gae_lambda_one_is_discounted_return_minus_value():
    rng = np.random.default_rng(0)
    r = rng.normal(size=6)
    v = rng.normal(size=6)
    nv = np.append(v[1:], 0.0)
    end = np.zeros(6)
    end[-1] = 1
    term = end.copy()
    _adv, ret = gae(r, v, nv, term, end, gamma=0.9, lam=1.0)
    mc = np.array([sum(0.9**k * r[t + k] for k in range(6 - t)) for t in range(6)])
    np.testing.assert_allclose(ret, mc, atol=1e-12)


def test_gae_rejects_mismatched_shapes_and_bad_gamma():
    with pytest.raises(InvalidInputError):
        gae(np.zeros(3), np.zeros(4), np.zeros(3), np.zeros(3), np.zeros(3), gamma=0.9, lam=0.9)
    with pytest.raises(InvalidInputError):
        gae(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), gamma=1.5, lam=0.9)


def test_penalised_advantage_hand_values():
    np.testing.assert_allclose(penalised_advantage(np.array([3.0]), np.array([1.0]), 2.0), [1.0 / 3.0])
    np.testing.assert_allclose(penalised_advantage(np.array([3.0]), np.array([1.0]), 0.0), [3.0])
    with pytest.raises(InvalidInputError):
        penalised_advantage(np.zeros(1), np.zeros(1), -1.0)


def test_clipped_surrogate_hand_values():
    logp_old = torch.zeros(4, dtype=torch.float64)
    logp = torch.log(torch.tensor([1.5, 0.5, 1.1, 0.9], dtype=torch.float64))
    adv = torch.tensor([1.0, 1.0, -1.0, -1.0], dtype=torch.float64)
    # ε = 0.2: min(ρA, clip(ρ)A) = [min(1.5, 1.2), min(.5, .8), min(−1.1, −1.1), min(−.9, −.9)]
    loss = clipped_surrogate_loss(logp, logp_old, adv, 0.2)
    assert float(loss) == pytest.approx(-(1.2 + 0.5 - 1.1 - 0.9) / 4)


def test_clipped_surrogate_gradient_vanishes_outside_clip_region():
    logp = torch.tensor([math.log(1.5)], dtype=torch.float64, requires_grad=True)
    loss = clipped_surrogate_loss(logp, torch.zeros(1, dtype=torch.float64), torch.ones(1, dtype=torch.float64), 0.2)
    loss.backward()
    assert logp.grad is not None and float(logp.grad[0]) == 0.0


def test_value_loss_and_normalise_and_kl():
    assert float(value_loss(torch.tensor([1.0, 3.0]), torch.tensor([0.0, 0.0]))) == pytest.approx(5.0)
    z = normalise(np.array([1.0, 2.0, 3.0]))
    assert z.mean() == pytest.approx(0.0) and z.std() == pytest.approx(1.0, rel=1e-6)
    np.testing.assert_allclose(normalise(np.full(4, 7.0)), 0.0)
    same = torch.tensor([-1.0, -2.0])
    assert approx_kl(same, same) == 0.0
    assert approx_kl(torch.tensor([0.0]), torch.tensor([math.log(2.0)])) == pytest.approx(
        math.log(2.0) - 0.5
    )  # ρ = ½: (ρ − 1) − log ρ


def test_gaussian_log_prob_matches_torch():
    rng = np.random.default_rng(1)
    a, mu, ls = rng.normal(size=(5, 2)), rng.normal(size=(5, 2)), rng.normal(size=2) * 0.3
    ref = torch.distributions.Normal(torch.tensor(mu), torch.exp(torch.tensor(ls))).log_prob(torch.tensor(a)).sum(-1)
    np.testing.assert_allclose(gaussian_log_prob(a, mu, ls), ref.numpy(), atol=1e-12)
    # hand value: standard normal at 0 in 1-D
    assert float(gaussian_log_prob(np.zeros(1), np.zeros(1), np.zeros(1))) == pytest.approx(
        -0.5 * math.log(2 * math.pi)
    )


def test_lagrange_step_hand_values_and_projection():
    assert lagrange_step(1.0, 35.0, 25.0, 0.1, 100.0) == pytest.approx(2.0)
    assert lagrange_step(1.0, 15.0, 25.0, 0.05, 100.0) == pytest.approx(0.5)
    assert lagrange_step(0.2, 0.0, 25.0, 0.1, 100.0) == 0.0
    assert lagrange_step(99.0, 1e6, 25.0, 0.1, 100.0) == 100.0
    with pytest.raises(InvalidInputError):
        lagrange_step(0.0, float("nan"), 25.0, 0.1, 100.0)


def test_multiplier_rises_while_over_limit_and_falls_after():
    lm = LagrangeMultiplier(LagrangeConfig(cost_limit=25.0, lr=0.01, method="gradient", init=0.0))
    assert lm.config.cost_limit == 25.0 and LagrangeConfig().cost_limit == 25.0
    over = [lm.update(c) for c in (60.0, 50.0, 40.0, 30.0)]
    assert all(b > a for a, b in zip([0.0, *over], over))
    under = [lm.update(c) for c in (10.0, 5.0, 0.0)]
    assert all(b < a for a, b in zip([over[-1], *under], under))
    state = lm.state_dict()
    other = LagrangeMultiplier(LagrangeConfig(cost_limit=25.0, lr=0.01, method="gradient"))
    other.load_state_dict(state)
    assert other.value == lm.value


def test_lagrange_config_validation():
    with pytest.raises(InvalidInputError):
        LagrangeConfig(cost_limit=-1.0)
    with pytest.raises(InvalidInputError):
        LagrangeConfig(lr=0.0)
    with pytest.raises(InvalidInputError):
        LagrangeConfig(init=5.0, upper=1.0)


def test_rollout_buffer_bootstraps_truncation_and_rollout_end():
    buf = RolloutBuffer(horizon=2, num_envs=2, obs_dim=1, act_dim=1)
    z = np.zeros(2)
    # env 0 truncates at step 0 with V(final) = 10; env 1 runs on.
    buf.add(
        np.zeros((2, 1)),
        np.zeros((2, 1)),
        z,
        np.array([1.0, 1.0]),
        z,
        np.array([0.0, 0.0]),
        z,
        z,
        np.array([1.0, 0.0]),
        boot_r=np.array([10.0, 0.0]),
        boot_c=z,
    )
    buf.add(np.zeros((2, 1)), np.zeros((2, 1)), z, np.array([1.0, 1.0]), z, np.array([0.0, 2.0]), z, z, z)
    batch = buf.finish(np.array([5.0, 5.0]), z, gamma=1.0, lam=1.0, cost_gamma=1.0, cost_lam=1.0)
    adv = batch.adv_r.reshape(2, 2)
    # env 0: A0 = 1 + 10 − 0 = 11 (cut); A1 = 1 + 5 − 0 = 6
    # env 1: δ0 = 1 + 2 − 0 = 3, δ1 = 1 + 5 − 2 = 4 → A1 = 4, A0 = 7
    np.testing.assert_allclose(adv[:, 0], [11.0, 6.0])
    np.testing.assert_allclose(adv[:, 1], [7.0, 4.0])
    assert not buf.full and buf.ptr == 0
