"""Training throughput (Algorithm 1 end to end) and the learning parts on the filter's hot path."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from resdob.app.perf import Measurement, rate, time_per_call

if TYPE_CHECKING:
    from resdob.app.training import Trainer
    from resdob.core import MethodName

DESCRIPTION = "end-to-end training env steps/s (ppo-lag, res-dob-cbf on PointGoal1, paper disturbances)"
SUITE = "training"
TARGET_STEPS_PER_S = 1000.0


def _trainer(method: MethodName, *, num_envs: int, epoch_steps: int, workers: int) -> Trainer:
    from resdob.app.training import TrainConfig, Trainer

    cfg = TrainConfig(method=method, num_envs=num_envs, rollout_steps=epoch_steps, env_workers=workers, seed=0)
    return Trainer(cfg)


def run(quick: bool) -> list[Measurement]:
    """Epochs of real training (rollouts through the filter, residual and PPO updates) per second."""
    import torch

    from resdob.core import TransitionBatch
    from resdob.learning import MLPResidual

    torch.set_num_threads(1)
    out: list[Measurement] = []
    num_envs, epoch_steps = 8, (64 if quick else 250)
    repeats = 2 if quick else 4
    variants: list[tuple[MethodName, int]] = [("ppo-lag", 0), ("res-dob-cbf", 0)]
    if not quick:
        variants.append(("res-dob-cbf", 2))
    for method, workers in variants:
        tr = _trainer(method, num_envs=num_envs, epoch_steps=epoch_steps, workers=workers)
        try:
            steps = num_envs * epoch_steps

            def epoch(tr=tr, steps=steps) -> int:
                tr.run_epoch()
                return steps

            out.append(
                rate(
                    epoch,
                    suite=SUITE,
                    name=f"train {method}, PointGoal1 paper, {num_envs} envs, {workers} env workers",
                    repeats=repeats,
                    target=TARGET_STEPS_PER_S if method == "res-dob-cbf" else None,
                    note=f"one epoch = {steps} env steps incl. filter, DOB, residual and PPO updates",
                )
            )
        finally:
            tr.close()

    # The residual on the filter's hot path: numpy inference vs the filter's own QP.
    tr = _trainer("res-dob-cbf", num_envs=num_envs, epoch_steps=8, workers=0)
    try:
        tr.reset([0] * num_envs)
        res: MLPResidual = tr.residual  # type: ignore[assignment]
        x1 = tr.x[0].copy()
        xb = tr.x.copy()
        xs = [x1, x1 + 1e-6]
        flip = [0]

        def predict() -> object:
            flip[0] ^= 1  # alternate two states so the one-entry cache never hits
            return res.predict(xs[flip[0]])

        out.append(time_per_call(predict, suite=SUITE, name="residual Δf, Δg numpy inference, 1 state"))
        out.append(time_per_call(lambda: res.jac_delta_f(xb), suite=SUITE, name=f"residual ∂Δf/∂x, batch {num_envs}"))
        flt = tr.layer.filter
        u = np.zeros((num_envs, 2))
        specs = tr._specs()
        est = tr.layer.observer.estimate if tr.layer.observer is not None else None
        est = dataclasses.replace(est, bound=np.full(num_envs, 0.3)) if est is not None else None
        out.append(
            time_per_call(
                lambda: flt.filter_batch(xb, u, specs, disturbance=est),  # type: ignore[union-attr]
                suite=SUITE,
                name=f"RES-DOB-CBF filter_batch, {num_envs} envs (incl. residual)",
            )
        )
        rng = np.random.default_rng(0)
        batch = TransitionBatch(
            x=xb, u=rng.uniform(-1, 1, (num_envs, 2)), x_next=xb + 0.001, dt_s=np.full(num_envs, 0.02)
        )
        name = f"residual update ({num_envs} new + window, batch {res.config.batch_size})"
        out.append(time_per_call(lambda: res.update(batch), suite=SUITE, name=name))
        obs = tr.obs.copy()
        out.append(time_per_call(lambda: tr.agent.act(obs), suite=SUITE, name=f"policy act, {num_envs} envs"))
        obs_dim, act_dim = tr.obs_dim, tr.act_dim
    finally:
        tr.close()
    out.extend(ppo_update_per_sample(obs_dim, act_dim, quick=quick))
    return out


def ppo_update_per_sample(obs_dim: int, act_dim: int, *, quick: bool) -> list[Measurement]:
    """One pass of PPO's update over a 2000-row rollout, per row: the old update beside the new one.

    Old: float64 networks, a ``torch.distributions`` object and separate policy and critic
    steps per minibatch. New: float32, one backward of the combined loss and one clipped
    step. Each at minibatch 256 (the old default) and 64 (the new one, four times the
    gradient steps per row). Timed on this process's CPU clock, which other jobs on a
    shared machine move less than the wall clock.
    """
    import time

    from resdob.learning import PPOLagConfig, PPOLagrangian, RolloutBatch

    rows = 2000
    rng = np.random.default_rng(0)
    batch = RolloutBatch(
        obs=rng.normal(size=(rows, obs_dim)),
        act=rng.normal(size=(rows, act_dim)) * 0.5,
        logp=np.full(rows, -2.0),
        adv_r=rng.normal(size=rows),
        adv_c=rng.normal(size=rows),
        ret_r=rng.normal(size=rows),
        ret_c=np.abs(rng.normal(size=rows)),
    )
    old = {"float32": False, "fused_update": False, "separate_advantages": False}
    new = {"float32": True, "fused_update": True, "separate_advantages": True}
    out = []
    for mb in (256, 64):
        for label, flags in (("old", old), ("new", new)):
            cfg = PPOLagConfig(update_epochs=1, target_kl=1e9, minibatch_size=mb, **flags)  # type: ignore[arg-type]
            agent = PPOLagrangian(obs_dim, act_dim, cfg, seed=0)
            agent.update(batch, 0.0)  # warm-up
            samples = []
            for _ in range(3 if quick else 9):
                t0 = time.process_time()
                agent.update(batch, 0.0)
                samples.append((time.process_time() - t0) / rows * 1e6)
            out.append(
                Measurement.from_samples(
                    samples,
                    suite=SUITE,
                    name=f"PPO update per sample, minibatch {mb}, {label}",
                    unit="us CPU",
                    note=f"one pass over {rows} rows, obs {obs_dim}, hidden {cfg.hidden}",
                )
            )
    return out
