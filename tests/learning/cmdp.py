"""A small constrained MDP whose constrained optimum is known, for PPO-Lagrangian tests.

Each episode lasts ``L`` steps; the observation is the time fraction and a
constant. A step with action ``a`` earns ``r = −(a − 1)²`` and costs
``c = clip(a + 1, 0, 2)``. Unconstrained, ``a = 1`` (cost 2 per step); with an
episode-cost limit ``d = L``, the constraint ``L·E[a + 1] ≤ L`` binds and the
optimum is ``a = 0`` with return ``−L·(1 + σ²) → −L`` and ``λ* = 2``.
"""

from __future__ import annotations

import numpy as np

from resdob.learning import PPOLagrangian, RolloutBuffer


class VecCMDP:
    def __init__(self, num_envs: int, length: int = 25) -> None:
        self.n, self.length = num_envs, length
        self.t = np.zeros(num_envs, dtype=int)

    def obs(self) -> np.ndarray:
        return np.stack([self.t / self.length, np.ones(self.n)], axis=1)

    def reset(self) -> np.ndarray:
        self.t[:] = 0
        return self.obs()

    def step(self, a: np.ndarray):
        a = a[:, 0]
        r = -((a - 1.0) ** 2)
        c = np.clip(a + 1.0, 0.0, 2.0)
        self.t += 1
        trunc = self.t >= self.length
        final = self.obs()
        self.t[trunc] = 0
        return self.obs(), r, c, trunc, final


def train_cmdp(agent: PPOLagrangian, epochs: int, num_envs: int = 8, length: int = 25):
    """Roll out ``epochs`` epochs of one episode per env; return per-epoch (cost, return, λ, mean a)."""
    env = VecCMDP(num_envs, length)
    buf = RolloutBuffer(length, num_envs, 2, 1)
    history = []
    for _ in range(epochs):
        obs = env.reset()
        ep_r = np.zeros(num_envs)
        ep_c = np.zeros(num_envs)
        means = []
        for _ in range(length):
            act = agent.act(obs)
            nxt, r, c, trunc, final = env.step(act.action)
            boot_r, boot_c = agent.values(final)
            buf.add(
                act.obs, act.action, act.logp, r, c, act.value_r, act.value_c, np.zeros(num_envs), trunc, boot_r, boot_c
            )
            ep_r += r
            ep_c += c
            means.append(act.mean[:, 0].mean())
            obs = nxt
        lv_r, lv_c = agent.values(obs)
        cfg = agent.config
        batch = buf.finish(lv_r, lv_c, gamma=cfg.gamma, lam=cfg.lam, cost_gamma=cfg.cost_gamma, cost_lam=cfg.cost_lam)
        stats = agent.update(batch, float(ep_c.mean()))
        history.append((float(ep_c.mean()), float(ep_r.mean()), stats["multiplier"], float(np.mean(means))))
    return np.asarray(history)
