"""PPO-Lagrangian on a constrained MDP with a known constrained optimum."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from resdob.core import InvalidInputError
from resdob.learning import LagrangeConfig, PPOLagConfig, PPOLagrangian
from tests.learning.cmdp import train_cmdp

CFG = PPOLagConfig(
    hidden=(16,),
    minibatch_size=50,
    update_epochs=10,
    policy_lr=3e-3,
    critic_lr=3e-3,
    target_kl=0.05,
    # λ* = 2 is the multiplier of the raw advantages, which the combined rule keeps in scale
    # (standardising A_r alone rescales λ* by 1/std(A_r)); the rule that steps λ by the excess
    # is the one whose sign properties the tests below state.
    separate_advantages=False,
    lagrange=LagrangeConfig(cost_limit=25.0, lr=0.05, method="gradient", init=0.0),
)
EPOCHS = 90


@pytest.fixture(scope="module")
def history():
    torch.set_num_threads(1)
    return train_cmdp(PPOLagrangian(2, 1, CFG, seed=0), EPOCHS)


def test_cost_settles_at_the_limit_and_return_near_optimum(history):
    cost, ret, lam, mean_a = history[-15:].T
    assert abs(cost.mean() - 25.0) < 1.5, cost
    assert ret.mean() > -27.0, ret  # optimum −25·(1 + σ²) → −25
    assert abs(mean_a.mean()) < 0.06, mean_a  # constrained optimum a* = 0 (unconstrained: 1)
    assert abs(lam.mean() - 2.0) < 0.4, lam  # λ* = dr/da / dc/da = 2 at a = 0


def test_multiplier_tracks_the_sign_of_the_excess(history):
    cost, _, lam, _ = history.T
    prev = np.concatenate([[0.0], lam[:-1]])
    over = cost > 25.0
    assert np.any(over[:10]), "the run should start over the limit (the policy first chases reward)"
    assert np.all(lam[over] > prev[over]), "λ must rise on every epoch whose cost exceeds the limit"
    under = (cost < 25.0) & (prev > 0)
    assert np.any(under)
    assert np.all(lam[under] < prev[under]), "λ must fall on every epoch under the limit"
    peak = int(np.argmax(lam))
    assert np.all(cost[max(peak - 3, 0) : peak + 1] > 25.0) and lam[-1] < lam[peak]


def test_seeded_agent_repeats_exactly():
    a = train_cmdp(PPOLagrangian(2, 1, CFG, seed=3), 3)
    b = train_cmdp(PPOLagrangian(2, 1, CFG, seed=3), 3)
    np.testing.assert_array_equal(a, b)
    c = train_cmdp(PPOLagrangian(2, 1, CFG, seed=4), 3)
    assert not np.array_equal(a, c)


def test_state_dict_round_trip_continues_identically():
    agent = PPOLagrangian(2, 1, CFG, seed=5)
    train_cmdp(agent, 2)
    clone = PPOLagrangian(2, 1, CFG, seed=99)
    clone.load_state_dict(agent.state_dict())
    np.testing.assert_array_equal(train_cmdp(agent, 2), train_cmdp(clone, 2))


def test_act_shapes_and_input_validation():
    agent = PPOLagrangian(3, 2, CFG, seed=0)
    out = agent.act(np.zeros((4, 3)))
    assert out.action.shape == (4, 2) and out.logp.shape == (4,) and out.value_c.shape == (4,)
    np.testing.assert_allclose(out.log_prob(out.action), out.logp)
    det = agent.act(np.zeros((4, 3)), deterministic=True)
    np.testing.assert_array_equal(det.action, det.mean)
    with pytest.raises(InvalidInputError):
        agent.act(np.zeros((4, 2)))
    with pytest.raises(InvalidInputError):
        agent.act(np.full((1, 3), np.nan))
    with pytest.raises(InvalidInputError):
        PPOLagConfig(gamma=1.5)


def test_defaults_are_float32_with_small_heads_and_the_fused_update_fits_the_critics():
    from resdob.learning import RolloutBatch

    # CleanRL-sized minibatches, so a 256-row batch takes several steps per pass
    agent = PPOLagrangian(3, 2, PPOLagConfig(hidden=(16,), minibatch_size=64, update_epochs=10), seed=0)
    assert all(p.dtype == torch.float32 for p in agent.policy.parameters())
    out = agent.act(np.random.default_rng(0).normal(size=(64, 3)))
    assert out.action.dtype == np.float64 and np.abs(out.value_r).max() < 0.1  # gain-0.01 critic heads
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(256, 3))
    batch = RolloutBatch(
        obs=obs, act=rng.normal(size=(256, 2)) * 0.1, logp=np.full(256, -1.0),
        adv_r=rng.normal(size=256), adv_c=rng.normal(size=256),
        ret_r=obs[:, 0] + 1.0, ret_c=np.abs(obs[:, 1]),
    )  # fmt: skip
    first = agent.update(batch, 10.0)
    for _ in range(5):
        last = agent.update(batch, 10.0)
    assert last["value_loss_r"] < 0.5 * first["value_loss_r"]
    assert last["value_loss_c"] < first["value_loss_c"]
    # cost 10 is under the limit 25: the PID terms are ≤ 0 (integral clipped at 0), so λ = 0
    assert agent.config.lagrange.method == "pid" and agent.multiplier.value == 0.0
