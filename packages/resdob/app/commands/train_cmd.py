"""``resdob train``: safe-RL training with one of the paper's five methods (Algorithm 1).

Writes into ``--out``: ``config.json`` (the resolved config), ``metrics.csv``
(one row per epoch), ``tensorboard/`` (the same metrics as TensorBoard
scalars, unless ``--no-tensorboard``), ``last.pt`` and numbered checkpoints, ``curve.png``
(reward and cost against steps) and ``summary.json``. Ctrl-C saves the last
epoch-boundary checkpoint; ``--resume`` continues from it exactly.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from resdob.core import InvalidInputError, add_config_arguments, config_from_args, json_dumps

HELP = "Train PPO-Lagrangian with a safety filter (ppo-lag, cbf, dob-cbf, res-cbf, res-dob-cbf)."
DEFAULT_OUT = Path("runs/train")


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the run flags (every :class:`~resdob.app.training.TrainConfig` field) and the I/O flags."""
    from resdob.app.training import TrainConfig

    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"run directory (default: {DEFAULT_OUT})")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last checkpoint (its config; --steps may extend it)",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="start afresh in --out, deleting a previous run's files there"
    )
    parser.add_argument("--no-progress", action="store_true", help="no live progress bar")
    parser.add_argument(
        "--no-tensorboard", action="store_true", help="write no TensorBoard event files (default: OUT/tensorboard)"
    )
    add_config_arguments(parser, TrainConfig)


def _given_flags(args: argparse.Namespace) -> list[str]:
    """Destinations of every TrainConfig flag given on the command line."""
    from resdob.app.training import TrainConfig

    names: list[str] = []

    def walk(cls: type, prefix: str) -> None:
        for f in dataclasses.fields(cls):
            factory = f.default_factory
            if factory is not dataclasses.MISSING and dataclasses.is_dataclass(base := factory()):
                walk(type(base), f"{prefix}{f.name}_")
            elif getattr(args, f"{prefix}{f.name}", None) is not None:
                names.append(f"{prefix}{f.name}")

    walk(TrainConfig, "")
    return names


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Train, show progress, write the run directory; return the summary."""
    from resdob.app import training as tr
    from resdob.app.validate import output_dir

    out: Path = output_dir(args.out)
    if args.resume:
        cfg = tr.load_config(out)
        extra = [n for n in _given_flags(args) if n != "steps"]
        if extra:
            raise InvalidInputError(f"--resume continues the saved config; only --steps may change (got {extra})")
        if args.steps is not None:
            cfg = dataclasses.replace(cfg, steps=int(args.steps))
    else:
        cfg = config_from_args(tr.TrainConfig, args)
        if args.overwrite and out.exists():
            for old in [*out.glob("epoch_*.pt"), *(out / f for f in tr.RUN_FILES)]:
                old.unlink(missing_ok=True)
        if (out / tr.CHECKPOINT).exists():
            raise InvalidInputError(f"{out} already holds a run; pass --resume to continue it or choose another --out")

    print(
        f"resdob train: {cfg.env_id} · {cfg.method} · disturbance {cfg.disturbance} · seed {cfg.seed} · "
        f"{cfg.epochs} epochs × {cfg.steps_per_epoch} steps → {out}",
        flush=True,
    )
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.epochs * cfg.steps_per_epoch, unit="step", unit_scale=True, file=sys.stderr)
        if args.resume:
            bar.update(min(cfg.epochs, _epochs_done(out)) * cfg.steps_per_epoch)

    def on_steps(k: int) -> None:
        if bar is not None:
            bar.update(k)

    def on_phase(phase: str) -> None:
        if bar is not None:
            bar.set_description_str(phase, refresh=True)

    def on_epoch(m: tr.EpochMetrics) -> None:
        if bar is not None:
            bar.set_postfix(ret=f"{m.episode_return:.2f}", cost=f"{m.episode_cost:.1f}", lam=f"{m.multiplier:.2f}")
        else:
            print(
                f"epoch {m.epoch:4d}  steps {m.steps:8d}  return {m.episode_return:8.3f}  cost {m.episode_cost:7.2f}"
                f"  λ {m.multiplier:6.3f}  interventions {m.interventions:.3f}",
                flush=True,
            )

    try:
        result = tr.train(
            cfg,
            out,
            resume=args.resume,
            on_epoch=on_epoch,
            on_steps=on_steps,
            on_phase=on_phase,
            tensorboard=not args.no_tensorboard,
        )
    finally:
        if bar is not None:
            bar.set_description_str("done", refresh=True)
            bar.close()
    rows = tr.read_metrics(out / tr.METRICS_FILE)
    summary: dict[str, Any] = {
        "env_id": cfg.env_id,
        "method": cfg.method,
        "seed": cfg.seed,
        "epochs": result.epochs_done,
        "steps": result.steps_done,
        "interrupted": result.interrupted,
        "out": str(out),
        "curve": str(out / tr.CURVE_FILE),
        "metrics": str(out / tr.METRICS_FILE),
        "checkpoint": str(out / tr.CHECKPOINT),
        "summary": str(out / tr.SUMMARY_FILE),
        "tensorboard": None if args.no_tensorboard else str(out / tr.TENSORBOARD_DIR),
        "wall_s": sum(r["wall_s"] for r in rows),
        "final": tr.summarise(rows),
    }
    if summary["wall_s"] > 0:
        summary["steps_per_s"] = result.steps_done / summary["wall_s"]
    (out / tr.SUMMARY_FILE).write_text(json_dumps(summary, indent=2, sort_keys=True))
    fin = summary["final"]
    print(
        f"done: {result.steps_done} steps in {result.epochs_done} epochs; last epochs: return "
        f"{fin['episode_return']:.3f}, cost {fin['episode_cost']:.2f}, interventions {fin['interventions']:.3f}"
    )
    print(f"curve:   {summary['curve']}")
    print(f"summary: {summary['summary']}")
    if summary["tensorboard"]:
        print(f"tensorboard --logdir {summary['tensorboard']}")
    if result.interrupted:
        print(f"interrupted: checkpoint saved at epoch {result.epochs_done}; continue with --resume --out {out}")
        summary["exit_code"] = 130
    return summary


def _epochs_done(out: Path) -> int:
    from resdob.app import training as tr

    path = out / tr.METRICS_FILE
    return len(tr.read_metrics(path)) if path.exists() else 0
