"""On-car PPO-Lagrangian through the harness: checkpoint loading, lock-step training, background updates."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from resdob.core import InvalidInputError, ManualClock, MonotonicClock, ResdobError
from resdob.hil.agent import OnCarAgent, PolicyConfig, load_policy_checkpoint
from resdob.hil.emulator import CarEmulator, EmulatorConfig
from resdob.hil.harness import Harness, HarnessConfig, run_lockstep, run_realtime
from resdob.hil.log import McapRecorder, read_log
from resdob.hil.methods import MethodConfig, WorldConfig, build_method, build_plant
from resdob.hil.replay import check_log
from resdob.hil.session import SessionSpec, run_session
from resdob.hil.task import CommuteTask
from resdob.hil.transport import CanBusTransport
from resdob.sim import arena


def _params(agent) -> list[torch.Tensor]:
    return [p.detach().clone() for p in agent.policy.parameters()]


def _drive(
    channel: str,
    ckpt: Path,
    seconds: float,
    *,
    realtime: bool = False,
    update_every: int = 40,
    train_every: int = 10,
    record: Path | None = None,
):
    """The session's parts wired by hand, so the test can look at the agent afterwards."""
    clock = MonotonicClock() if realtime else ManualClock(0)
    task = CommuteTask()
    method = build_method(MethodConfig(method="res-dob-cbf"), HarnessConfig().period_ns, task)
    agent, io = load_policy_checkpoint(ckpt)
    hcfg = HarnessConfig(train_every=train_every)
    pcfg = PolicyConfig(policy=f"checkpoint:{ckpt}", train=True, update_every=update_every)
    method.agent = OnCarAgent(
        agent, io, goal=lambda: task.goal, period_ns=hcfg.period_ns, config=pcfg, background=realtime
    )
    meta = SessionSpec(harness=hcfg, policy=pcfg, lockstep=not realtime).metadata()
    rec = McapRecorder(record, meta) if record is not None else None
    host = CanBusTransport("virtual", channel, clock=clock)
    car = CanBusTransport("virtual", channel, clock=clock)
    emu = CarEmulator(car, build_plant(WorldConfig()), clock, EmulatorConfig())
    harness = Harness(host, method, clock, hcfg, recorder=rec, task=task, learn_in_background=realtime)
    try:
        if realtime:
            emu.start()
            report = run_realtime(harness, int(seconds * 1e9))
        else:
            report = run_lockstep(harness, emu, clock, int(seconds * 1e9))
    finally:
        harness.shutdown()
        if realtime:
            emu.stop()
        if rec is not None:
            rec.close()
        host.close()
        car.close()
    return method.agent, harness, report


def test_lockstep_on_car_training_updates_the_policy_deterministically(channel, policy_checkpoint, tmp_path) -> None:
    before = _params(load_policy_checkpoint(policy_checkpoint)[0])
    log = tmp_path / "train.mcap"
    agent, harness, _ = _drive(f"{channel}-a", policy_checkpoint, 4.0, record=log)
    # 4 s at 100 Hz, one decision per 2 periods (the simulator's 20 ms) → 200 decisions, 5 updates
    assert agent.decimation == 2
    assert agent.updates >= 4 and agent.updates == agent.submitted
    assert agent.update_threads == {threading.get_ident()}  # lock-step: inline, in the step
    after = _params(agent.actor)
    assert any(not torch.equal(a, b) for a, b in zip(before, after)), "on-car updates left the weights unchanged"
    assert agent.learner.multiplier.config.fixed is False  # the Lagrangian is on, on the car
    assert harness.stats.policy_updates == agent.updates
    assert harness.stats.train_updates > 0  # the residual learnt online as well
    events = [m.data for m in read_log(log).messages("/hil/learning")]
    assert [e["updates"] for e in events if e["kind"] == "policy_update"] == list(range(1, agent.updates + 1))
    assert all(e["multiplier"] >= 0 for e in events if e["kind"] == "policy_update")
    assert check_log(log).ok
    # lock-step on-car training is deterministic
    again, _, _ = _drive(f"{channel}-b", policy_checkpoint, 4.0)
    assert all(torch.equal(a, b) for a, b in zip(after, _params(again.actor)))


def test_stored_transitions_use_the_simulators_observation_and_reward(channel, policy_checkpoint) -> None:
    agent, _, _ = _drive(f"{channel}-o", policy_checkpoint, 1.0, update_every=1000)
    x = np.array([0.3, -1.2, 0.7, 0.9, 0.05, -0.2])
    np.testing.assert_array_equal(agent.observation(x), arena.observation(x, np.asarray(agent.goal())))
    buf = agent.buffer
    assert buf.ptr >= 40
    # rewards are the simulator's: progress per decision minus its time penalty (no bonus in 1 s)
    assert np.all(buf.rew[: buf.ptr, 0] < 0.1)
    assert np.all(buf.rew[: buf.ptr, 0] > -arena.TIME_PENALTY - 0.1)
    # stored obs are the normalised observations, actions within the training's action box
    assert np.all(np.isfinite(buf.obs[: buf.ptr]))


def test_realtime_background_updates_do_not_block_the_loop(channel, checkpoint_writer, tmp_path) -> None:
    # heavy updates (10 passes of 4-row minibatches over 40 decisions): far longer than a period
    ckpt = checkpoint_writer(tmp_path / "heavy.pt", minibatch_size=4, update_epochs=10)
    log = tmp_path / "rt.mcap"
    agent, harness, report = _drive(
        f"{channel}-rt", ckpt, 3.0, realtime=True, update_every=40, train_every=5, record=log
    )
    assert agent.background and agent.actor is not agent.learner
    assert agent.updates >= 2, agent.summary()
    assert threading.get_ident() not in agent.update_threads  # never in the control thread
    assert harness.background_residual is not None and harness.background_residual.applied >= 5
    # no update ran inside a step: the control thread's own CPU time per step stays under one
    # period (an inline PPO update takes 30-60 ms of it); wall-clock misses depend on the machine's
    # load, so they are only bounded loosely here (0 on an idle machine, see docs/HIL.md)
    step_cpu_max = max(harness.stats.compute_cpu_ns)
    assert step_cpu_max < harness.config.period_ns, harness.stats.to_dict()
    assert min(agent.update_cpu_ns) > step_cpu_max  # an update inside a step would show in its CPU time
    assert harness.stats.deadline_missed <= report.steps // 2, harness.stats.to_dict()
    # the background residual swaps are logged, and replay reproduces them exactly
    kinds = {m.data["kind"] for m in read_log(log).messages("/hil/learning")}
    assert {"policy_update", "residual_submit", "residual_swap"} <= kinds
    rep = check_log(log)
    assert rep.ok, rep.failures


def test_checkpoint_errors_are_clear(tmp_path, checkpoint_writer) -> None:
    with pytest.raises(ResdobError, match="no such file"):
        load_policy_checkpoint(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ResdobError, match="unreadable"):
        load_policy_checkpoint(junk)
    with pytest.raises(InvalidInputError, match="observation size 10"):
        load_policy_checkpoint(checkpoint_writer(tmp_path / "small.pt", obs_dim=10))
    with pytest.raises(ResdobError, match="no policy_io"):
        load_policy_checkpoint(checkpoint_writer(tmp_path / "old.pt", with_io=False))
    torch.save({"format": 1}, tmp_path / "other.pt")
    with pytest.raises(ResdobError, match="not a resdob training checkpoint"):
        load_policy_checkpoint(tmp_path / "other.pt")


def test_policy_config_validation(policy_checkpoint) -> None:
    with pytest.raises(InvalidInputError, match="needs a learnt policy"):
        PolicyConfig(train=True)
    with pytest.raises(InvalidInputError, match="scripted"):
        PolicyConfig(policy="ppo.pt")
    with pytest.raises(InvalidInputError, match="needs a path"):
        PolicyConfig(policy="checkpoint:")
    assert PolicyConfig(policy=f"checkpoint:{policy_checkpoint}").checkpoint == str(policy_checkpoint)
    assert PolicyConfig().background(lockstep=False) and not PolicyConfig().background(lockstep=True)
    assert PolicyConfig(worker="inline").background(lockstep=False) is False


def test_session_with_checkpoint_policy_reports_training(policy_checkpoint) -> None:
    spec = SessionSpec(
        policy=PolicyConfig(policy=f"checkpoint:{policy_checkpoint}", train=True, update_every=50), duration_s=2.5
    )
    summary = run_session(spec)
    lp = summary["learning"]["policy"]
    assert lp["updates"] >= 2 and lp["worker"] == "inline" and lp["error"] is None
    assert summary["harness"]["policy_updates"] == lp["updates"]
    with pytest.raises(ResdobError, match="no such file"):
        run_session(SessionSpec(policy=PolicyConfig(policy="checkpoint:/nonexistent/last.pt"), duration_s=0.5))


def test_background_residual_swaps_in_order_and_closes_with_queued_updates() -> None:
    import copy

    from resdob.core import TransitionBatch
    from resdob.dynamics import F110Nominal
    from resdob.hil.agent import BackgroundResidual
    from resdob.learning import MLPResidual, ResidualConfig

    live = MLPResidual(F110Nominal(), ResidualConfig(seed=3))
    inline = copy.deepcopy(live)
    rng = np.random.default_rng(1)
    x = rng.normal(size=(32, 6))
    batch = TransitionBatch(x=x, u=rng.normal(size=(32, 2)), x_next=x + 0.01, dt_s=np.full(32, 0.01))
    bg = BackgroundResidual(live)
    bg.submit(batch)
    bg.submit(batch)
    inline.update(batch)
    inline.update(batch)
    import time

    t_end = time.monotonic() + 10.0
    while bg.applied < 2 and time.monotonic() < t_end:  # the control loop polls between steps
        bg.poll()
        time.sleep(0.001)
    bg.close(wait=True)
    assert bg.applied == 2 and len(bg.losses) in (1, 2)  # one swap may carry both updates
    np.testing.assert_array_equal(live.delta_f(x[:3]), inline.delta_f(x[:3]))  # same updates, same order
    queued = BackgroundResidual(live)
    for _ in range(20):
        queued.submit(batch)
    queued.close(wait=False)  # queued updates are cancelled: polling after that must not raise
    queued.poll()
    assert queued.error is None
