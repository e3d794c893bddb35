"""Algorithm 1 on the toy env: the loop's contract, determinism and exact resume."""

from __future__ import annotations

import csv
import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from resdob.app.training import (
    CHECKPOINT,
    CONFIG_FILE,
    CURVE_FILE,
    METRICS_FILE,
    EpochMetrics,
    TrainConfig,
    Trainer,
    env_id,
    load_checkpoint,
    load_config,
    make_env,
    read_metrics,
    train,
)
from resdob.core import METHOD_NAMES, InvalidInputError
from resdob.methods import method_spec
from tests.learning.toy_env import one_thread, tiny_config, toy_env, toy_layer


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    one_thread()


def _metric_rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r.pop("wall_s")
    return rows


def test_env_ids_and_config_validation():
    assert env_id("point", "goal1") == "resdob/PointGoal1-v0"
    assert env_id("car", "push2") == "resdob/CarPush2-v0"
    assert env_id("f110", "arena") == "resdob/F110Arena-v0"
    with pytest.raises(InvalidInputError):
        env_id("point", "arena")
    with pytest.raises(InvalidInputError):
        TrainConfig(steps=0)
    with pytest.raises(InvalidInputError):
        method_spec("sac")
    cfg = TrainConfig()
    assert (cfg.robot, cfg.task, cfg.method, cfg.disturbance) == ("point", "goal1", "res-dob-cbf", "paper")
    assert cfg.ppo.lagrange.cost_limit == 25.0
    with pytest.raises(InvalidInputError, match="applies to the F1/10 arena"):
        TrainConfig(arena_start="anywhere")  # a Safety-Gym task has no arena starts
    arena_cfg = TrainConfig(robot="f110", task="arena", arena_start="anywhere", backend="drake")
    assert make_env(arena_cfg).unwrapped.config.arena_start == "anywhere"


def test_method_presets_switch_the_right_parts():
    got = {n: (method_spec(n).filter, method_spec(n).observer, method_spec(n).residual) for n in METHOD_NAMES}
    assert got == {
        "ppo-lag": (False, False, False),
        "cbf": (True, False, False),
        "dob-cbf": (True, True, False),
        "res-cbf": (True, False, True),
        "res-dob-cbf": (True, True, True),
    }


def test_filtered_action_is_executed_and_stored(monkeypatch):
    cfg = tiny_config("res-cbf", steps=80)
    tr = Trainer(cfg, env_factory=toy_env, layer_factory=toy_layer)
    executed: list[np.ndarray] = []
    orig = tr.envs.step

    def spy(u):
        executed.append(np.asarray(u).copy())
        return orig(u)

    tr.envs.step = spy
    stored_logp = {}
    orig_add = tr.buffer.add

    def add_spy(obs, act, logp, *rest, **kw):
        stored_logp.setdefault("acts", []).append(np.asarray(act).copy())
        stored_logp.setdefault("logp", []).append(np.asarray(logp).copy())
        return orig_add(obs, act, logp, *rest, **kw)

    tr.buffer.add = add_spy
    m = tr.run_epoch()
    assert m.interventions > 0, "the toy filter should intervene at least once"
    acts = np.concatenate(stored_logp["acts"])
    ex = np.concatenate(executed)
    # every executed (filtered) action is the stored action mapped to controls
    np.testing.assert_allclose(tr.amap.to_control(acts), ex, atol=1e-12)
    braked = ex[:, 0] == 0.0
    assert braked.any()
    np.testing.assert_allclose(acts[braked, 0], 0.0, atol=1e-12)  # to_policy(0) = 0 for the [-1, 1] box


def test_seeded_runs_repeat_exactly(tmp_path):
    cfg = tiny_config("res-cbf")
    a = train(cfg, tmp_path / "a", env_factory=toy_env, layer_factory=toy_layer)
    b = train(cfg, tmp_path / "b", env_factory=toy_env, layer_factory=toy_layer)
    assert _metric_rows(tmp_path / "a" / METRICS_FILE) == _metric_rows(tmp_path / "b" / METRICS_FILE)
    sa, sb = load_checkpoint(tmp_path / "a" / CHECKPOINT), load_checkpoint(tmp_path / "b" / CHECKPOINT)
    for k, v in sa["agent"]["policy"].items():
        assert torch.equal(v, sb["agent"]["policy"][k])
    assert len(a.metrics) == len(b.metrics) == cfg.epochs
    c = train(tiny_config("res-cbf", seed=8), tmp_path / "c", env_factory=toy_env, layer_factory=toy_layer)
    assert [m.episode_return for m in c.metrics] != [m.episode_return for m in a.metrics]


def _weights_equal(a: dict, b: dict) -> None:
    for part_name in ("policy", "critic_r", "critic_c"):
        for k, v in a["agent"][part_name].items():
            assert torch.equal(v, b["agent"][part_name][k]), (part_name, k)


def _stopped_then_resumed(cfg, out: Path, stop: int) -> None:
    train(cfg, out, env_factory=toy_env, layer_factory=toy_layer, stop_after_epochs=stop)
    train(load_config(out), out, resume=True, env_factory=toy_env, layer_factory=toy_layer)


def test_episodes_run_on_across_epochs_and_envs_are_reset_once(tmp_path):
    """Rollouts of 40 steps, episodes of 60: the envs are reset at the start only, episodes end mid-rollout."""
    tr = Trainer(tiny_config("res-cbf"), env_factory=toy_env, layer_factory=toy_layer)
    resets: list[list[int | None]] = []
    orig = tr.envs.reset

    def spy(seeds):
        resets.append(list(seeds))
        return orig(seeds)

    tr.envs.reset = spy
    try:
        ms = [tr.run_epoch() for _ in range(4)]
    finally:
        tr.close()
    assert len(resets) == 1
    # 160 steps per env at 60 per episode: episodes end at steps 60 and 120 (epochs 2 and 3), none in 1 and 4
    assert [m.episodes for m in ms] == [0, 2, 2, 0]
    assert tr.k == 160  # the observer's clock ran on, never restarted by an epoch


@pytest.mark.parametrize("method", ["ppo-lag", "res-cbf"])
def test_resume_is_deterministic_and_keeps_the_epochs_before_it(tmp_path, method):
    """Resuming twice from one checkpoint gives the same run; epochs up to the checkpoint are the full run's.

    After the resume the run is not the uninterrupted one: the resume restarts every episode
    (seeds from (seed, epoch)), while the uninterrupted run's episodes ran on.
    """
    cfg = tiny_config(method)
    train(cfg, tmp_path / "full", env_factory=toy_env, layer_factory=toy_layer)
    part = train(cfg, tmp_path / "part", env_factory=toy_env, layer_factory=toy_layer, stop_after_epochs=2)
    assert part.epochs_done == 2
    assert load_config(tmp_path / "part") == cfg
    shutil.copytree(tmp_path / "part", tmp_path / "part2")
    for d in ("part", "part2"):
        train(load_config(tmp_path / d), tmp_path / d, resume=True, env_factory=toy_env, layer_factory=toy_layer)
    full, p1, p2 = (_metric_rows(tmp_path / d / METRICS_FILE) for d in ("full", "part", "part2"))
    assert p1 == p2 and len(p1) == len(full) == cfg.epochs
    assert p1[:2] == full[:2]
    assert p1[2:] != full[2:]  # the resume restarted the episodes the full run continued
    sp, sp2 = load_checkpoint(tmp_path / "part" / CHECKPOINT), load_checkpoint(tmp_path / "part2" / CHECKPOINT)
    _weights_equal(sp, sp2)
    # the reward and cost scalers' statistics are part of the checkpoint and come back on resume
    mid = load_checkpoint(tmp_path / "part" / "epoch_00002.pt")
    assert mid["agent"]["reward_scaler"]["rms"]["count"] == pytest.approx(2 * 2 * 40, abs=1e-3)
    tr = Trainer(cfg, env_factory=toy_env, layer_factory=toy_layer)
    try:
        tr.load_state_dict(mid)
        assert tr.agent.reward_scaler.scale == pytest.approx(
            float(np.sqrt(mid["agent"]["reward_scaler"]["rms"]["var"][0] + 1e-8))
        )
        assert tr.agent.reward_scaler.scale != 1.0
    finally:
        tr.close()
    if method == "res-cbf":
        for wf, wp in zip(sp["residual"]["W"], sp2["residual"]["W"]):
            np.testing.assert_array_equal(wf, wp)
        assert sp["residual"]["updates"] == sp2["residual"]["updates"] > 0


def test_interrupt_saves_boundary_checkpoint_and_resume_is_deterministic(tmp_path, monkeypatch):
    cfg = tiny_config("res-cbf")
    _stopped_then_resumed(cfg, tmp_path / "ref", stop=2)
    calls = {"n": 0}
    orig = Trainer.run_epoch

    def flaky(self, on_steps=None, on_phase=None):
        calls["n"] += 1
        if calls["n"] == 3:
            # simulate Ctrl-C in the middle of epoch 3, after some of its steps ran
            self.envs.step(np.zeros((2, 2)))
            raise KeyboardInterrupt
        return orig(self, on_steps, on_phase)

    monkeypatch.setattr(Trainer, "run_epoch", flaky)
    res = train(cfg, tmp_path / "int", env_factory=toy_env, layer_factory=toy_layer)
    assert res.interrupted and res.epochs_done == 2
    assert load_checkpoint(tmp_path / "int" / CHECKPOINT)["epoch"] == 2
    monkeypatch.setattr(Trainer, "run_epoch", orig)
    train(cfg, tmp_path / "int", resume=True, env_factory=toy_env, layer_factory=toy_layer)
    # the interrupted run, resumed, is the run resumed from a clean stop at the same epoch
    assert _metric_rows(tmp_path / "ref" / METRICS_FILE) == _metric_rows(tmp_path / "int" / METRICS_FILE)


def test_run_directory_contents(tmp_path):
    cfg = tiny_config("cbf")
    train(cfg, tmp_path, env_factory=toy_env, layer_factory=toy_layer)
    for name in (CONFIG_FILE, METRICS_FILE, CHECKPOINT, CURVE_FILE, "epoch_00002.pt", "epoch_00004.pt"):
        assert (tmp_path / name).exists(), name
    assert (tmp_path / CURVE_FILE).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with (tmp_path / METRICS_FILE).open() as fh:
        header = next(csv.reader(fh))
    assert header == EpochMetrics.columns()
    for col in (
        "steps",
        "episode_return",
        "episode_cost",
        "cost_rate",
        "interventions",
        "infeasible",
        "multiplier",
        "dob_error",
    ):
        assert col in header
    assert load_config(tmp_path) == cfg


def test_env_workers_do_not_change_results(tmp_path):
    """Envs stepped in two worker processes give the same run as in-process (real PointGoal1)."""
    cfg = TrainConfig(
        method="res-dob-cbf", backend="drake", steps=2 * 3 * 30, num_envs=3, rollout_steps=30, episode_length=30,
        seed=2,
        ppo=tiny_config().ppo, residual=tiny_config().residual,
    )  # fmt: skip
    train(cfg, tmp_path / "inproc", workers=0)
    train(cfg, tmp_path / "workers", workers=2)
    assert _metric_rows(tmp_path / "inproc" / METRICS_FILE) == _metric_rows(tmp_path / "workers" / METRICS_FILE)


@pytest.mark.parametrize("where", ["before_snapshot", "before_metrics_row"])
def test_interrupt_at_an_epoch_edge_keeps_checkpoint_metrics_and_summary_in_step(tmp_path, monkeypatch, where):
    """Ctrl-C can land (a) after an epoch's counters moved but before its snapshot, or
    (b) after the epoch finished but before its metrics row was written. Either way the
    result, the checkpoint and metrics.csv must agree, and resuming must equal a run resumed from a
    clean stop at that epoch."""
    one_thread()
    cfg = tiny_config("res-cbf", seed=11)
    expected = 1 if where == "before_snapshot" else 2
    _stopped_then_resumed(cfg, tmp_path / "ref", stop=expected)
    orig_run, orig_state = Trainer.run_epoch, Trainer.state_dict
    calls = {"run": 0}

    def run_epoch(self, on_steps=None, on_phase=None):
        calls["run"] += 1
        m = orig_run(self, on_steps, on_phase)
        if where == "before_metrics_row" and calls["run"] == 2:
            raise KeyboardInterrupt  # epoch 2 done and snapshotted, row not yet written
        return m

    def state_dict(self):
        if where == "before_snapshot" and calls["run"] == 2 and self.epoch == 2:
            raise KeyboardInterrupt  # epoch counter is 2, snapshot still at epoch 1
        return orig_state(self)

    monkeypatch.setattr(Trainer, "run_epoch", run_epoch)
    monkeypatch.setattr(Trainer, "state_dict", state_dict)
    res = train(cfg, tmp_path / "int", env_factory=toy_env, layer_factory=toy_layer)
    assert res.interrupted and res.epochs_done == expected == len(res.metrics)
    assert load_checkpoint(tmp_path / "int" / CHECKPOINT)["epoch"] == expected
    assert len(_metric_rows(tmp_path / "int" / METRICS_FILE)) == expected
    monkeypatch.setattr(Trainer, "run_epoch", orig_run)
    monkeypatch.setattr(Trainer, "state_dict", orig_state)
    train(cfg, tmp_path / "int", resume=True, env_factory=toy_env, layer_factory=toy_layer)
    assert _metric_rows(tmp_path / "ref" / METRICS_FILE) == _metric_rows(tmp_path / "int" / METRICS_FILE)


def test_arena_pretraining_ignoring_the_hazard_gives_a_checkpoint_the_car_loads(tmp_path):
    """`resdob train --robot f110 --task arena --method ppo-lag --ppo-lagrange-fixed`: λ stays at λ₀, and
    resdob.hil loads the checkpoint with the training's action map and control period."""
    import dataclasses

    from resdob.hil.agent import load_policy_checkpoint
    from resdob.learning import PPOLagConfig
    from resdob.sim import arena

    ppo = PPOLagConfig(hidden=(16, 16), minibatch_size=50, update_epochs=1)
    ppo = dataclasses.replace(ppo, lagrange=dataclasses.replace(ppo.lagrange, fixed=True, cost_limit=0.0))
    cfg = TrainConfig(
        robot="f110",
        task="arena",
        method="ppo-lag",
        steps=200,
        num_envs=1,
        rollout_steps=100,
        episode_length=100,
        ppo=ppo,
    )
    res = train(cfg, tmp_path)
    lam0 = cfg.ppo.lagrange.init
    assert lam0 == 0.001  # λ₀: the cost term weighs 0.001/1.001 of the advantage
    assert [m.multiplier for m in res.metrics] == [lam0, lam0]  # cost limit 0 would have raised λ had it moved
    state = load_checkpoint(tmp_path / CHECKPOINT)
    io = state["policy_io"]
    assert io["obs_dim"] == arena.OBS_DIM and io["act_dim"] == 2 and io["control_dt_s"] == 0.02
    agent, pio = load_policy_checkpoint(tmp_path / CHECKPOINT)
    trainer = Trainer(cfg)
    try:
        np.testing.assert_array_equal(pio.action_map.lo, trainer.amap.lo)
        np.testing.assert_array_equal(pio.action_map.hi, trainer.amap.hi)
    finally:
        trainer.close()
    assert pio.episode_length == 100 and agent.updates == 2
    for a, b in zip(
        agent.policy.parameters(), torch.load(tmp_path / CHECKPOINT, weights_only=False)["agent"]["policy"].values()
    ):
        assert torch.equal(a.detach(), b)


def test_a_run_from_before_decoupled_rollouts_still_loads(tmp_path):
    """Its config.json has epoch_steps and no backend: it ran epochs of that length on the Drake envs."""
    import json

    from resdob.core import config_to_dict

    data = config_to_dict(TrainConfig(method="cbf", rollout_steps=250))
    data.pop("rollout_steps")
    data.pop("backend")
    data["epoch_steps"] = 250
    (tmp_path / "config.json").write_text(json.dumps(data))
    cfg = load_config(tmp_path)
    assert (cfg.rollout_steps, cfg.backend, cfg.method) == (250, "drake", "cbf")


def test_a_run_from_before_the_deadlock_escape_loads_without_it(tmp_path):
    """Its safety options store no circulation key: it trained with the escape off, so it evaluates so."""
    import json

    from resdob.core import config_to_dict

    assert TrainConfig().safety.circulation  # the default now
    data = config_to_dict(TrainConfig(method="cbf"))
    del data["safety"]["circulation"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert not load_config(tmp_path).safety.circulation
    data["safety"]["circulation"] = True
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert load_config(tmp_path).safety.circulation
    # nor the escape at walls, from before 22 Dec 2026
    del data["safety"]["circulation_walls"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert not load_config(tmp_path).safety.circulation_walls
    assert TrainConfig().safety.circulation_walls


def test_the_run_reports_how_often_the_dob_error_exceeded_its_bound_and_the_input_lag_shrinks_it(tmp_path):
    """Real PointGoal1 with the paper's disturbances: each epoch's mean and largest ‖d̂ − d‖ and the share
    of steps above the γ the filter used; with the actuators' lag in the model all three fall."""
    from resdob.methods import SafetyOptions

    rows = {}
    for lag in (None, (0.05, 0.2)):
        cfg = TrainConfig(
            method="dob-cbf", backend="mujoco", steps=2 * 8 * 100, num_envs=8, rollout_steps=100, seed=1,
            ppo=tiny_config().ppo, safety=SafetyOptions(dob_input_lag_s=lag),
        )  # fmt: skip
        train(cfg, tmp_path / str(lag), tensorboard=False)
        rows[lag] = [{k: float(v) for k, v in r.items()} for r in _metric_rows(tmp_path / str(lag) / METRICS_FILE)]
    for rs in rows.values():
        for r in rs:
            assert 0.0 <= r["dob_over_bound"] <= 1.0 and r["dob_error_max"] >= r["dob_error"] > 0
    held, lagged = rows[None], rows[(0.05, 0.2)]
    mean = lambda rs, k: sum(r[k] for r in rs) / len(rs)  # noqa: E731
    assert mean(lagged, "dob_error") < 0.6 * mean(held, "dob_error")
    assert mean(lagged, "dob_over_bound") < 0.5 * mean(held, "dob_over_bound")


def test_resuming_a_run_from_before_the_dob_bound_columns_fills_them_with_nan(tmp_path):
    cfg = tiny_config("dob-cbf")
    train(cfg, tmp_path, env_factory=toy_env, layer_factory=toy_layer)
    path = tmp_path / METRICS_FILE
    with path.open() as fh:
        old = [r[:-2] for r in csv.reader(fh)]  # the file as written before dob_error_max / dob_over_bound
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(old)
    longer = dataclasses.replace(cfg, steps=cfg.steps * 2)
    train(longer, tmp_path, resume=True, env_factory=toy_env, layer_factory=toy_layer)
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * (len(old) - 1)
    assert all(r["dob_over_bound"] == r["dob_error_max"] == "nan" for r in rows[: len(old) - 1])
    assert [list(r.values())[:-2] for r in rows[: len(old) - 1]] == old[1:]  # nothing of the old rows lost
    assert len(read_metrics(path)) == len(rows)  # every row reads back as floats


def test_with_a_modelled_lag_the_residual_learns_from_the_input_the_model_saw():
    """res-dob-cbf with the actuators' lag: the residual's transitions carry the hold's mean of ū (what the
    observer integrates), not the held command; without the lag they carry the command itself."""
    from resdob.methods import SafetyOptions

    for lag in (None, (0.05, 0.2)):
        cfg = TrainConfig(
            method="res-dob-cbf", backend="mujoco", steps=4 * 50, num_envs=4, rollout_steps=50, seed=3,
            ppo=tiny_config().ppo, residual=tiny_config().residual, safety=SafetyOptions(dob_input_lag_s=lag),
        )  # fmt: skip
        tr = Trainer(cfg)
        tr.reset([0, 1, 2, 3])
        used = []
        orig = tr._estimate

        def spy(orig=orig, used=used):
            est = orig()
            used.append(est)
            return est

        tr._estimate = spy  # type: ignore[method-assign]
        for _ in range(6):
            vs = tr.vector_step(tr.agent.act(tr.obs))
            est = used[-1]
            if lag is None:
                assert est.input_state is None
                np.testing.assert_array_equal(vs.transitions[1], vs.u)
            else:
                assert tr.layer.input_lag is not None and est.input_state is not None
                expected = tr.layer.input_lag.advance(np.asarray(est.input_state), vs.u, tr.dt_s)[0]
                np.testing.assert_allclose(vs.transitions[1], expected)
                if tr.k > 2:
                    assert not np.allclose(vs.transitions[1], vs.u)
