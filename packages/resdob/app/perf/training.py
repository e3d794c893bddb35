"""Training throughput (Algorithm 1 end to end) and the learning parts on the filter's hot path."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from resdob.app.perf import Measurement, rate, time_per_call

if TYPE_CHECKING:
    from resdob.app.training import Trainer
    from resdob.core import MethodName

DESCRIPTION = (
    "end-to-end training env steps/s (ppo-lag, res-dob-cbf on PointGoal1, paper disturbances; "
    "batched MuJoCo backend at the defaults beside the Drake reference; full runs add Car and F1/10)"
)
SUITE = "training"
TARGET_STEPS_PER_S = 9000.0
"""res-dob-cbf on the default (batched) backend: 8× the 2026-12-13 loop on an idle 2-core machine of this kind."""


def _trainer(
    method: MethodName, *, backend: str, robot: str = "point", task: str = "goal1", num_envs: int,
    rollout_steps: int, workers: int = 0,
) -> Trainer:  # fmt: skip
    from resdob.app.training import TrainConfig, Trainer

    cfg = TrainConfig(
        method=method, backend=backend, robot=robot, task=task, num_envs=num_envs,  # type: ignore[arg-type]
        rollout_steps=rollout_steps, env_workers=workers, seed=0,
    )  # fmt: skip
    return Trainer(cfg)


def run(quick: bool) -> list[Measurement]:
    """Epochs of real training (rollouts through the filter, residual and PPO updates) per second."""
    import torch

    from resdob.app.training import TrainConfig
    from resdob.core import TransitionBatch
    from resdob.learning import MLPResidual

    torch.set_num_threads(1)
    out: list[Measurement] = []
    default = TrainConfig()
    repeats = 2 if quick else 4
    batched = (default.num_envs, 32 if quick else default.rollout_steps)
    drake = (8, 32 if quick else 250)
    variants: list[tuple[MethodName, str, str, str, tuple[int, int], int]] = [
        ("ppo-lag", "mujoco", "point", "goal1", batched, 0),
        ("res-dob-cbf", "mujoco", "point", "goal1", batched, 0),
        ("res-dob-cbf", "drake", "point", "goal1", drake, 0),
    ]
    if not quick:
        variants += [
            ("ppo-lag", "drake", "point", "goal1", drake, 0),
            ("res-dob-cbf", "drake", "point", "goal1", drake, 2),
            ("res-dob-cbf", "mujoco", "car", "goal1", batched, 0),
            ("res-dob-cbf", "mujoco", "f110", "arena", batched, 0),
        ]
    for method, backend, robot, task, (num_envs, rollout), workers in variants:
        tr = _trainer(
            method, backend=backend, robot=robot, task=task, num_envs=num_envs, rollout_steps=rollout, workers=workers
        )
        try:
            steps = num_envs * rollout

            def epoch(tr=tr, steps=steps) -> int:
                tr.run_epoch()
                return steps

            out.append(
                rate(
                    epoch,
                    suite=SUITE,
                    name=f"train {method}, {robot}/{task} paper, {backend}, {num_envs} envs, {workers} env workers",
                    repeats=repeats,
                    target=TARGET_STEPS_PER_S
                    if (method, backend, robot) == ("res-dob-cbf", "mujoco", "point")
                    else None,
                    note=f"one epoch = {steps} env steps incl. filter, DOB, residual and PPO updates",
                )
            )
        finally:
            tr.close()

    # The residual on the filter's hot path: numpy inference vs the filter's own QP.
    num_envs = 8
    tr = _trainer("res-dob-cbf", backend="drake", num_envs=num_envs, rollout_steps=8)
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
    """One pass of PPO's update over a 4096-row rollout, per row: the old update beside the new one.

    Old: float64 networks, a ``torch.distributions`` object and separate policy and critic
    steps per minibatch. New: float32, one backward of the combined loss and one clipped
    step. Each at minibatch 256 (the old default), 64 (CleanRL's gradient steps per row)
    and 1024 (the default now: a sixteenth of those steps, each on sixteen times the rows).
    Timed on this process's CPU clock, which other jobs on a shared machine move less than
    the wall clock.
    """
    import time

    from resdob.learning import PPOLagConfig, PPOLagrangian, RolloutBatch

    rows = 4096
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
    for mb in (256, 64, 1024):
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
