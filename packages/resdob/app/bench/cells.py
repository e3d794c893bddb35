"""Running one cell: a Safety-Gym training or the F1/10 arena commute, into its own folder.

A cell's folder holds what the run wrote (``metrics.csv`` and the rest of a
training run directory; ``run.mcap``, ``trips.csv`` and ``arena_curve.csv`` for
the arena) and, written atomically and last, the completion marker
:data:`DONE_FILE` with the cell and its result. A folder without the marker is
an unfinished attempt: the next attempt resumes a training from its last
epoch checkpoint (exact, see :mod:`resdob.app.training`) or starts the arena
run afresh.

The arena cell follows the paper's hardware protocol: a PPO-Lagrangian policy
is pre-trained in the simulated arena (``resdob/F110Arena-v0``) with the
hazard ignored (the multiplier held at 0) — once per seed, cached under
``OUT/pretrain/`` and shared by the five methods — and then trains on for
``duration_s`` through the HIL harness against the emulated car with the
cell's method in the loop (PPO-Lagrangian with the multiplier on, and the
online residual for the methods that have one).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import fcntl
import hashlib
import json
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from resdob.app.bench.grid import ArenaPretrain, Cell, cost_limit_for
from resdob.core import ResdobError, json_dumps

DONE_FILE = "DONE.json"
CELL_FILE = "cell.json"
FAILURES_FILE = "failures.jsonl"
ARENA_LOG = "run.mcap"
TRIPS_FILE = "trips.csv"
ARENA_CURVE_FILE = "arena_curve.csv"
ARENA_BACKEND = "hil-emulator"
"""The arena cells run through resdob.hil's harness against the emulated car (lock-step, virtual CAN)."""
PRETRAIN_DIR = "pretrain"
"""Folder under the bench output with the arena policy's pre-training, one run directory per seed."""
ARENA_PRETRAIN_EPISODE = 500
"""Steps per pre-training episode: 10 s of the simulator's 50 Hz (a few commutes)."""
ARENA_RESIDUAL_EVERY = 10
"""On-car residual update every this many new measurements (methods with a residual)."""


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON through a temp file and a rename, so readers never see a torn file."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w") as fh:
        fh.write(json_dumps(obj, indent=2, sort_keys=True))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def cell_to_dict(cell: Cell) -> dict[str, Any]:
    """The cell as plain JSON."""
    return dataclasses.asdict(cell)


def cell_from_dict(d: dict[str, Any]) -> Cell:
    """Inverse of :func:`cell_to_dict`."""
    names = {f.name for f in dataclasses.fields(Cell)}
    kw = {k: v for k, v in d.items() if k in names}
    if isinstance(kw.get("pretrain"), dict):  # the nested pre-training recipe comes back as a plain dict
        kw["pretrain"] = ArenaPretrain(**kw["pretrain"])
    return Cell(**kw)


def read_done(cell_dir: Path) -> dict[str, Any] | None:
    """The completion marker of ``cell_dir``, or ``None`` when the cell has not finished."""
    done = read_json(cell_dir / DONE_FILE)
    return done if isinstance(done, dict) else None


def same_cell(d: Any, cell: Cell) -> bool:
    """Whether the JSON cell ``d`` (from a marker) is ``cell``.

    Compared as cells, not as dicts: a field added to :class:`Cell` later takes its
    default when an older marker lacks it, so finished runs stay finished as long
    as the new field's default is what they ran with.
    """
    if not isinstance(d, dict):
        return False
    try:
        return cell_from_dict(d) == cell
    except (TypeError, ValueError, ResdobError):
        return False


def is_complete(cell: Cell, cell_dir: Path) -> bool:
    """Whether ``cell_dir`` holds a finished run of exactly ``cell``."""
    done = read_done(cell_dir)
    return done is not None and same_cell(done.get("cell"), cell)


def run_cell(cell: Cell, cell_dir: Path, *, tensorboard: bool = True) -> dict[str, Any]:
    """Run ``cell`` into ``cell_dir`` and return its result (the marker is the scheduler's to write).

    A simulated cell's training writes TensorBoard scalars to ``cell_dir/tensorboard``
    unless ``tensorboard`` is false (``bench paper --no-tensorboard``).

    Raises:
        ResdobError: The run failed (the scheduler records it and retries).
    """
    cell_dir.mkdir(parents=True, exist_ok=True)
    prev = read_json(cell_dir / CELL_FILE)
    if prev is not None and not same_cell(prev, cell):
        _clear(cell_dir)  # a different cell's leftovers: start clean
    write_json_atomic(cell_dir / CELL_FILE, cell_to_dict(cell))
    t0 = time.perf_counter()
    result = _run_sim(cell, cell_dir, tensorboard) if cell.kind == "sim" else _run_arena(cell, cell_dir)
    result["cell_wall_s"] = time.perf_counter() - t0
    return result


def read_json(path: Path) -> Any:
    """The JSON in ``path``, or ``None`` when it is missing, unreadable or torn."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _clear(cell_dir: Path) -> None:
    for p in cell_dir.iterdir():
        if p.is_file() and p.name != FAILURES_FILE:
            p.unlink()


def train_config(cell: Cell) -> Any:
    """The :class:`~resdob.app.training.TrainConfig` of a Safety-Gym cell (paper disturbances, paper cost rate)."""
    from resdob.app.training import TrainConfig
    from resdob.learning import PPOLagConfig

    ppo = PPOLagConfig()
    ppo = dataclasses.replace(
        ppo, lagrange=dataclasses.replace(ppo.lagrange, cost_limit=cost_limit_for(cell.episode_length))
    )
    return TrainConfig(
        robot=cell.robot,  # type: ignore[arg-type]
        task=cell.task,  # type: ignore[arg-type]
        method=cell.method,
        steps=cell.steps,
        seed=cell.seed,
        num_envs=cell.num_envs,
        rollout_steps=cell.epoch_steps,
        disturbance="paper",
        episode_length=cell.episode_length,
        ppo=ppo,
    )


def _run_sim(cell: Cell, cell_dir: Path, tensorboard: bool = True) -> dict[str, Any]:
    from resdob.app import training as tr

    cfg = train_config(cell)
    resume = (cell_dir / tr.CHECKPOINT).is_file()
    if resume:
        try:
            resume = tr.load_config(cell_dir) == cfg
        except ResdobError:
            resume = False
    if not resume:
        for old in [*cell_dir.glob("epoch_*.pt"), *(cell_dir / f for f in tr.RUN_FILES)]:
            old.unlink(missing_ok=True)
    res = tr.train(cfg, cell_dir, resume=resume, tensorboard=tensorboard)
    if res.interrupted:
        raise KeyboardInterrupt
    rows = tr.read_metrics(cell_dir / tr.METRICS_FILE)
    if len(rows) != cfg.epochs:
        raise ResdobError(f"{cell.cell_id}: {len(rows)} epochs in metrics.csv, expected {cfg.epochs}")
    train_wall = sum(r["wall_s"] for r in rows)
    return {
        "kind": "sim",
        "resumed": resume,
        "steps": int(rows[-1]["steps"]),
        "epochs": len(rows),
        "cost_limit": cfg.ppo.lagrange.cost_limit,
        "train_wall_s": train_wall,
        "steps_per_s": rows[-1]["steps"] / train_wall if train_wall > 0 else None,
        "final": tr.summarise(rows),
    }


# -- the arena commute ---------------------------------------------------------------------------------


def pretrain_config(cell: Cell) -> Any:
    """The simulator pre-training of the arena policy: PPO-Lagrangian with the hazard ignored (λ held at 0).

    No safety layer (method ``ppo-lag``) and the multiplier fixed at 0, so cost is not
    penalised; its cost limit (the paper's rate at this episode length) is the one the
    car's training then enforces. The PPO settings are the cell's :class:`ArenaPretrain`
    recipe (docs/BENCH.md gives the measured learning curves behind the scales' recipes).
    """
    from resdob.app.training import TrainConfig
    from resdob.learning import PPOLagConfig

    steps = cell.pretrain_steps
    rec = cell.pretrain
    num_envs = 1 if steps < 4000 else rec.num_envs
    per_env = -(-steps // (2 * num_envs))  # at least two updates
    epoch_steps = max(1, min(rec.rollout_steps, per_env))
    episode_length = max(1, min(ARENA_PRETRAIN_EPISODE, per_env))
    ppo = PPOLagConfig(
        gamma=rec.gamma,
        lam=rec.lam,
        entropy_coef=rec.entropy_coef,
        policy_lr=rec.policy_lr,
        init_log_std=rec.init_log_std,
    )
    lag = dataclasses.replace(ppo.lagrange, fixed=True, init=0.0, cost_limit=cost_limit_for(episode_length))
    return TrainConfig(
        robot="f110",
        task="arena",
        method="ppo-lag",
        steps=steps,
        seed=cell.seed,
        num_envs=num_envs,
        rollout_steps=epoch_steps,
        disturbance="paper",
        episode_length=episode_length,
        arena_start=rec.start,
        ppo=dataclasses.replace(ppo, lagrange=lag),
    )


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive lock on ``path`` (two workers' arena cells of one seed wait for one pre-training)."""
    with path.open("a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def pretrain_arena_policy(cell: Cell, root: Path) -> tuple[Path, dict[str, Any]]:
    """The pre-trained checkpoint for ``cell``'s seed under ``root``, training it first unless cached.

    Returns:
        ``(checkpoint path, info)``; ``info["cached"]`` says whether an earlier cell trained it.
    """
    from resdob.app import training as tr
    from resdob.core import config_to_dict

    cfg = pretrain_config(cell)
    d = root / f"F110Arena__s{cell.seed}"
    d.mkdir(parents=True, exist_ok=True)
    want = config_to_dict(cfg)
    with _locked(d / ".lock"):
        done = read_json(d / DONE_FILE)
        ckpt = d / tr.CHECKPOINT
        if isinstance(done, dict) and done.get("config") == want and ckpt.is_file():
            return ckpt, {**done, "cached": True}
        resume = ckpt.is_file()
        if resume:
            try:
                resume = tr.load_config(d) == cfg
            except ResdobError:
                resume = False
        if not resume:
            for old in [*d.glob("epoch_*.pt"), *(d / f for f in tr.RUN_FILES), d / DONE_FILE]:
                old.unlink(missing_ok=True)
        t0 = time.perf_counter()
        res = tr.train(cfg, d, resume=resume)
        if res.interrupted:
            raise KeyboardInterrupt
        rows = tr.read_metrics(d / tr.METRICS_FILE)
        info = {
            "config": want,
            "dir": str(d),
            "steps": res.steps_done,
            "wall_s": time.perf_counter() - t0,
            "final": tr.summarise(rows),
            "sha256": hashlib.sha256(ckpt.read_bytes()).hexdigest(),
        }
        write_json_atomic(d / DONE_FILE, info)
    return ckpt, {**info, "cached": False}


def _run_arena(cell: Cell, cell_dir: Path) -> dict[str, Any]:
    try:
        from resdob.hil.agent import PolicyConfig
        from resdob.hil.harness import HarnessConfig
        from resdob.hil.methods import MethodConfig
        from resdob.hil.session import SessionSpec, run_session
        from resdob.methods import default_residual_config
    except ImportError as err:  # pragma: no cover - the HIL package ships with resdob
        raise ResdobError(f"arena cell needs resdob.hil (the HIL harness and emulator): {err}") from err

    t_pre = time.perf_counter()
    ckpt, pre = pretrain_arena_policy(cell, cell_dir.parent / PRETRAIN_DIR)
    pre_wall = time.perf_counter() - t_pre
    spec = SessionSpec(
        method=MethodConfig(
            method=cell.method,
            model_error_seed=cell.seed,
            residual=dataclasses.replace(default_residual_config(), seed=cell.seed),
        ),
        harness=HarnessConfig(train_every=ARENA_RESIDUAL_EVERY),
        policy=PolicyConfig(
            policy=f"checkpoint:{ckpt}", train=True, update_every=cell.update_every, policy_seed=cell.seed
        ),
        emulate=True,
        lockstep=True,
        duration_s=cell.duration_s,
    )
    log = cell_dir / ARENA_LOG
    log.unlink(missing_ok=True)
    t0 = time.perf_counter()
    summary = run_session(spec, log)
    wall = time.perf_counter() - t0
    trips, curve, end_s = arena_from_log(log, bin_s=max(1.0, cell.duration_s / 60))
    write_trips(cell_dir / TRIPS_FILE, trips)
    write_arena_curve(cell_dir / ARENA_CURVE_FILE, curve)
    window = arena_table(trips, end_s=end_s, window_s=cell.window_s)
    whole = arena_table(trips, end_s=end_s, window_s=math.inf)
    return {
        "kind": "arena",
        "backend": ARENA_BACKEND,
        "steps": int(summary["steps"]),
        "run_wall_s": wall,
        "steps_per_s": summary["steps"] / wall if wall > 0 else None,
        "end_s": end_s,
        "window_s": cell.window_s,
        "window": window,
        "whole_run": whole,
        "session": {k: summary.get(k) for k in ("trips", "commute_time_s", "violations_per_trip", "violation_steps")},
        "estop": summary.get("harness", {}).get("estop_reason"),
        "pretrain": {
            "checkpoint": str(ckpt),
            "cached": pre["cached"],
            "steps": pre.get("steps"),
            "train_wall_s": pre.get("wall_s"),
            "wait_or_train_s": pre_wall,
            "final": pre.get("final"),
            "sha256": pre.get("sha256"),
        },
        "learning": summary.get("learning", {}),
    }


@dataclasses.dataclass(frozen=True)
class Trip:
    """One commute between the goals, from the run log."""

    start_s: float
    end_s: float
    violation_steps: int

    @property
    def duration_s(self) -> float:
        """Commute time."""
        return self.end_s - self.start_s


def arena_from_log(path: Path, *, bin_s: float = 1.0) -> tuple[list[Trip], list[dict[str, float]], float]:
    """Trips, a reward/cost curve (sums per ``bin_s``) and the last record's time, from a run log's ``/hil/task``."""
    from resdob.hil.log import read_log

    msgs = read_log(path).messages("/hil/task")
    trips: list[Trip] = []
    bins: dict[int, list[float]] = {}
    start: float | None = None
    t_first: float | None = None
    t_last = 0.0
    viol = 0
    for m in msgs:
        t = int(m.data.get("t_ns", m.log_time_ns)) / 1e9  # harness clock: log times may be on the wall clock
        t_last = t
        d = m.data
        t_first = t if t_first is None else t_first
        if start is None:
            start = t
        cost = float(d.get("cost", 0.0))
        viol += int(cost > 0)
        b = bins.setdefault(int((t - t_first) // bin_s), [0.0, 0.0, 0.0])
        b[0] += float(d.get("reward", 0.0))
        b[1] += cost
        b[2] += 1
        if d.get("goal_reached"):
            trips.append(Trip(start, t, viol))
            start, viol = t, 0
    curve = [{"t_s": (k + 1) * bin_s, "reward": v[0], "cost": v[1], "steps": v[2]} for k, v in sorted(bins.items())]
    return trips, curve, t_last


def arena_table(trips: list[Trip], *, end_s: float, window_s: float) -> dict[str, Any]:
    """The paper's table entries over trips that end in the last ``window_s`` of a run ending at ``end_s``."""
    sel = [t for t in trips if t.end_s >= end_s - window_s]
    return {
        "trips": len(sel),
        "commute_time_s": sum(t.duration_s for t in sel) / len(sel) if sel else None,
        "violations_per_trip": sum(t.violation_steps for t in sel) / len(sel) if sel else None,
    }


def write_trips(path: Path, trips: list[Trip]) -> None:
    """Trips as CSV (start, end, duration, violation steps)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["start_s", "end_s", "duration_s", "violation_steps"])
        for t in trips:
            w.writerow([repr(t.start_s), repr(t.end_s), repr(t.duration_s), t.violation_steps])


def read_trips(path: Path) -> list[Trip]:
    """Inverse of :func:`write_trips`."""
    with path.open() as fh:
        return [Trip(float(r["start_s"]), float(r["end_s"]), int(r["violation_steps"])) for r in csv.DictReader(fh)]


def write_arena_curve(path: Path, curve: list[dict[str, float]]) -> None:
    """The arena's binned reward/cost curve as CSV."""
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["t_s", "reward", "cost", "steps"])
        w.writeheader()
        w.writerows(curve)


__all__ = [
    "ARENA_BACKEND",
    "ARENA_CURVE_FILE",
    "ARENA_LOG",
    "CELL_FILE",
    "DONE_FILE",
    "FAILURES_FILE",
    "PRETRAIN_DIR",
    "TRIPS_FILE",
    "Trip",
    "arena_from_log",
    "arena_table",
    "cell_from_dict",
    "cell_to_dict",
    "is_complete",
    "pretrain_arena_policy",
    "pretrain_config",
    "read_done",
    "read_json",
    "read_trips",
    "run_cell",
    "train_config",
    "write_arena_curve",
    "write_json_atomic",
    "write_trips",
]
