"""Evaluation of a trained run: the deterministic policy through the method's safety layer.

The policy acts with its mean action; the residual model is frozen at its
checkpointed weights (no online updates), the observer runs as in training.
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from resdob.app.training import CHECKPOINT, LayerFactory, Trainer, derive_seed, load_checkpoint, load_config, make_env
from resdob.core import InvalidInputError, json_dumps

EVAL_DIR = "eval"
"""Default folder of ``resdob eval``'s files, inside the run directory."""
REPORT_FILE = "eval.json"
EPISODES_FILE = "episodes.csv"


@dataclass
class EpisodeReport:
    """One evaluation episode."""

    ret: float
    cost: float
    violations: int
    interventions: int
    infeasible: int
    steps: int


def evaluate(
    run_dir: Path,
    *,
    episodes: int,
    seed: int = 12345,
    video: Path | None = None,
    checkpoint: Path | None = None,
    env_factory: Callable[[], Any] | None = None,
    layer_factory: LayerFactory | None = None,
) -> dict[str, Any]:
    """Run ``episodes`` episodes of the run's policy and report return, cost, violations, interventions.

    Violations are steps with cost > 0; interventions are steps where the
    filter changed the action. Episodes run on the Drake reference env, whatever the training
    backend. ``video`` (``.gif`` or ``.mp4``) records the first episode.
    """
    if episodes < 1:
        raise InvalidInputError(f"--episodes must be ≥ 1, got {episodes}")
    # One episode at a time on the reference (Drake) Gymnasium env, which renders and records video;
    # the batched backend agrees with it (docs/SIM.md §9), so a policy trained on either is judged alike.
    cfg = dataclasses.replace(load_config(run_dir), num_envs=1, env_workers=0, backend="drake")
    state = load_checkpoint(checkpoint or run_dir / CHECKPOINT)
    render = "rgb_array" if video is not None else None
    factory = env_factory or partial(make_env, cfg, render_mode=render)
    trainer = Trainer(cfg, env_factory=factory, layer_factory=layer_factory)
    trainer.load_state_dict(state)
    frames: list[Any] = []
    reports: list[EpisodeReport] = []
    try:
        trainer.reset([derive_seed(seed, 0)])
        rep = EpisodeReport(0.0, 0.0, 0, 0, 0, 0)
        while len(reports) < episodes:
            act = trainer.agent.act(trainer.obs, deterministic=True, update_stats=False)
            vs = trainer.vector_step(act)
            rep.ret += float(vs.reward[0])
            rep.cost += float(vs.cost[0])
            rep.violations += int(vs.cost[0] > 0)
            rep.interventions += int(vs.intervened[0])
            rep.infeasible += vs.infeasible
            rep.steps += 1
            if video is not None and not reports:
                frame = getattr(trainer.envs, "render", lambda i: None)(0)
                if frame is not None:
                    frames.append(np.asarray(frame))
            if vs.finished:
                reports.append(rep)
                rep = EpisodeReport(0.0, 0.0, 0, 0, 0, 0)
    finally:
        trainer.close()
    if video is not None:
        _write_video(video, frames, fps=round(1.0 / trainer.dt_s))

    def mean(key: str) -> float:
        return float(np.mean([getattr(r, key) for r in reports]))

    total_steps = sum(r.steps for r in reports)
    return {
        "run": str(run_dir),
        "env_id": cfg.env_id,
        "method": cfg.method,
        "episodes": episodes,
        "checkpoint_epoch": int(state["epoch"]),
        "checkpoint_steps": int(state["steps"]),
        "return": mean("ret"),
        "return_std": float(np.std([r.ret for r in reports])),
        "cost": mean("cost"),
        "violations": mean("violations"),
        "interventions": mean("interventions"),
        "intervention_rate": sum(r.interventions for r in reports) / max(total_steps, 1),
        "infeasible": mean("infeasible"),
        "per_episode": [dataclasses.asdict(r) for r in reports],
        "video": None if video is None else str(video),
    }


def save_report(report: dict[str, Any], out_dir: Path) -> dict[str, str]:
    """Write ``report`` to ``out_dir/eval.json`` and its episodes to ``out_dir/episodes.csv``.

    Returns:
        The two paths, as ``{"report": ..., "episodes": ...}``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"report": str(out_dir / REPORT_FILE), "episodes": str(out_dir / EPISODES_FILE)}
    (out_dir / REPORT_FILE).write_text(json_dumps({**report, "files": paths}, indent=2, sort_keys=True))
    fields = [f.name for f in dataclasses.fields(EpisodeReport)]
    with (out_dir / EPISODES_FILE).open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["episode", *fields])
        writer.writeheader()
        for i, row in enumerate(report["per_episode"]):
            writer.writerow({"episode": i, **row})
    return paths


def _write_video(path: Path, frames: list[Any], *, fps: int) -> None:
    if not frames:
        raise InvalidInputError("the environment rendered no frames; cannot write a video")
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, frames, duration=1.0 / max(fps, 1))
    else:
        imageio.mimsave(path, frames, fps=max(fps, 1))
