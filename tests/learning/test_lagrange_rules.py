"""The multiplier's Adam and PID rules, the separate advantage combination and the return scaler,
against hand-computed values and the libraries they follow."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from resdob.core import InvalidInputError
from resdob.learning import (
    AdamState,
    LagrangeConfig,
    LagrangeMultiplier,
    PIDState,
    PPOLagConfig,
    adam_lagrange_step,
    pid_lagrange_step,
)
from resdob.learning.networks import ReturnScaler
from resdob.learning.ppo import gaussian_entropy_t, gaussian_log_prob, gaussian_log_prob_t, lagrangian_advantage


def test_adam_step_hand_values():
    # first step: m̂ = g, v̂ = g², so λ moves by lr (1 − ε-sized) against g = −(J_c − d), whatever |g|
    lam, st = adam_lagrange_step(0.001, AdamState(), 467.0, 25.0, 0.035, 100.0)
    assert lam == pytest.approx(0.001 + 0.035, abs=1e-9) and st.t == 1
    assert st.m == pytest.approx(0.1 * -442.0) and st.v == pytest.approx(0.001 * 442.0**2)
    # under the limit from λ = 0.01: the step would go below 0, the projection stops it at 0
    lam, _ = adam_lagrange_step(0.01, AdamState(), 0.0, 25.0, 0.035, 100.0)
    assert lam == 0.0
    lam, _ = adam_lagrange_step(99.99, AdamState(), 1e6, 25.0, 0.035, 100.0)
    assert lam == 100.0
    with pytest.raises(InvalidInputError):
        adam_lagrange_step(0.0, AdamState(), float("nan"), 25.0, 0.035, 100.0)


def test_adam_rule_matches_torch_adam_on_the_omnisafe_loss():
    costs = [467.0, 60.0, 30.0, 10.0, 5.0, 40.0, 25.0, 0.0]
    p = torch.nn.Parameter(torch.tensor(0.001, dtype=torch.float64))
    opt = torch.optim.Adam([p], lr=0.035)
    m = LagrangeMultiplier(LagrangeConfig(method="adam", init=0.001, lr=0.035))
    for c in costs:
        opt.zero_grad()
        (-p * (c - 25.0)).backward()
        opt.step()
        p.data.clamp_(0.0, 100.0)
        assert m.update(c) == pytest.approx(float(p.detach()), abs=1e-12)


def test_one_bad_epoch_moves_adam_by_lr_but_gradient_ascent_by_the_excess():
    """The issue's case: cost 467 took λ from 2.05 to 17.5 in one plain step."""
    g = LagrangeMultiplier(LagrangeConfig(method="gradient", init=2.05, lr=0.035))
    a = LagrangeMultiplier(LagrangeConfig(method="adam", init=2.05, lr=0.035))
    assert g.update(467.0) == pytest.approx(2.05 + 0.035 * 442.0)
    assert a.update(467.0) == pytest.approx(2.05 + 0.035, abs=1e-9)


def test_pid_step_hand_values():
    cfg = LagrangeConfig(method="pid", pid_kp=0.1, pid_ki=0.01, pid_kd=0.01, pid_ema=0.95, pid_d_delay=2)
    lam, st = pid_lagrange_step(PIDState(), 45.0, cfg)  # excess 20
    # I = 0.2; EMA excess = 0.05·20 = 1; EMA cost = 0.05·45 = 2.25; D = 2.25 − 0
    assert st.integral == pytest.approx(0.2) and st.delta_p == pytest.approx(1.0)
    assert st.cost_d == pytest.approx(2.25) and st.history == pytest.approx((0.0, 2.25))
    assert lam == pytest.approx(0.1 * 1.0 + 0.2 + 0.01 * 2.25)
    lam2, st2 = pid_lagrange_step(st, 5.0, cfg)  # excess −20
    # I = max(0, 0.2 − 0.2) = 0; EMA excess = 0.95 − 1 = −0.05; EMA cost = 2.1375 + 0.25 = 2.3875;
    # D compares with the cost EMA 2 updates ago (0): 2.3875
    assert st2.integral == pytest.approx(0.0) and st2.delta_p == pytest.approx(-0.05)
    assert st2.cost_d == pytest.approx(2.3875) and st2.history == pytest.approx((2.25, 2.3875))
    assert lam2 == pytest.approx(max(0.0, 0.1 * -0.05 + 0.0 + 0.01 * 2.3875))
    lam3, _ = pid_lagrange_step(PIDState(), 0.0, cfg)
    assert lam3 == 0.0  # never below 0


def test_multiplier_memory_round_trips_and_old_checkpoints_load():
    for method in ("adam", "pid"):
        m = LagrangeMultiplier(LagrangeConfig(method=method))
        for c in (60.0, 10.0, 40.0):
            m.update(c)
        clone = LagrangeMultiplier(LagrangeConfig(method=method))
        clone.load_state_dict(m.state_dict())
        assert [clone.update(c) for c in (30.0, 5.0)] == [m.update(c) for c in (30.0, 5.0)]
    old = LagrangeMultiplier(LagrangeConfig(method="adam"))
    old.load_state_dict({"value": 1.5})  # written before the Adam and PID rules
    assert old.value == 1.5 and old.update(60.0) > 1.5
    with pytest.raises(InvalidInputError):
        LagrangeConfig(method="sgd")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError):
        LagrangeConfig(pid_ema=1.0)


def test_lagrangian_advantage_separate_and_combined_hand_values():
    a_r = np.array([1.0, 2.0, 3.0])
    a_c = np.array([0.0, 0.0, 3.0])
    # separate: A_r standardised = [−√1.5, 0, √1.5], A_c centred = [−1, −1, 2]; λ = 1 → (Â_r − Â_c)/2
    s = math.sqrt(1.5)
    want = (np.array([-s, 0.0, s]) - np.array([-1.0, -1.0, 2.0])) / 2.0
    np.testing.assert_allclose(lagrangian_advantage(a_r, a_c, 1.0, separate=True), want, atol=1e-7)
    # combined: (A_r − A_c)/2 = [0.5, 1, 0], then standardised
    z = np.array([0.5, 1.0, 0.0])
    np.testing.assert_allclose(lagrangian_advantage(a_r, a_c, 1.0, separate=False), (z - z.mean()) / z.std(), atol=1e-7)
    # λ = 0: the separate rule is the standardised reward advantage, whatever the cost advantage
    np.testing.assert_allclose(lagrangian_advantage(a_r, 100 * a_c, 0.0, separate=True), [-s, 0.0, s], atol=1e-7)


def test_standardised_cost_advantage_weighs_by_lambda_alone():
    a_r = np.array([1.0, 2.0, 3.0])
    a_c = np.array([0.0, 0.0, 3.0])
    s = math.sqrt(1.5)
    # A_c standardised: centred [−1, −1, 2] / std √2
    c = np.array([-1.0, -1.0, 2.0]) / math.sqrt(2.0)
    got = lagrangian_advantage(a_r, a_c, 3.0, separate=True, standardise_cost=True)
    np.testing.assert_allclose(got, (np.array([-s, 0.0, s]) - 3.0 * c) / 4.0, atol=1e-7)
    # the cost critic's scale no longer matters, unlike the centred rule
    np.testing.assert_allclose(
        lagrangian_advantage(a_r, 1e-2 * a_c, 3.0, separate=True, standardise_cost=True), got, rtol=1e-5
    )
    assert not np.allclose(lagrangian_advantage(a_r, 1e-2 * a_c, 3.0, separate=True), got)
    with pytest.raises(InvalidInputError, match="needs separate_advantages"):
        PPOLagConfig(standardise_cost_advantage=True, separate_advantages=False)
    # a batch without cost: A_c is constant and contributes nothing
    np.testing.assert_allclose(
        lagrangian_advantage(a_r, np.zeros(3), 3.0, separate=True, standardise_cost=True), [-s / 4, 0.0, s / 4]
    )


def test_torch_log_prob_and_entropy_match_torch_distributions():
    rng = np.random.default_rng(0)
    mu, a, ls = rng.normal(size=(5, 2)), rng.normal(size=(5, 2)), np.array([-0.5, 0.3])
    ref = torch.distributions.Normal(torch.tensor(mu), torch.exp(torch.tensor(ls)))
    got = gaussian_log_prob_t(torch.tensor(a), torch.tensor(mu), torch.tensor(ls))
    np.testing.assert_allclose(got.numpy(), ref.log_prob(torch.tensor(a)).sum(-1).numpy(), atol=1e-12)
    np.testing.assert_allclose(got.numpy(), gaussian_log_prob(a, mu, ls), atol=1e-12)
    assert float(gaussian_entropy_t(torch.tensor(ls))) == pytest.approx(float(ref.entropy()[0].sum()))


def test_return_scaler_divides_by_the_std_of_discounted_returns_and_restarts_at_episode_ends():
    sc = ReturnScaler(gamma=0.5, eps=0.0)
    out1 = sc(np.array([2.0, 0.0]), np.array([0.0, 0.0]))  # G = [2, 0]: var 1 (count ~2) → /1
    np.testing.assert_allclose(out1, [2.0, 0.0], rtol=1e-6)
    out2 = sc(np.array([2.0, 4.0]), np.array([1.0, 0.0]))  # G = [3, 4]; all G seen: 2, 0, 3, 4
    var = np.var([2.0, 0.0, 3.0, 4.0])
    np.testing.assert_allclose(out2, np.array([2.0, 4.0]) / math.sqrt(var), rtol=1e-6)
    assert sc.ret is not None and sc.ret[0] == 0.0 and sc.ret[1] == 4.0  # env 0's episode ended
    clone = ReturnScaler(gamma=0.5, eps=0.0)
    clone.load_state_dict(sc.state_dict())
    np.testing.assert_array_equal(clone(np.ones(2), np.zeros(2)), sc(np.ones(2), np.zeros(2)))
