"""``resdob eval``: evaluate a training run's policy with its method's safety layer.

Writes ``eval.json`` (the summary and every episode) and ``episodes.csv`` into
``--out`` (default ``RUN_DIR/eval``); ``--video`` goes where it is asked to.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

HELP = "Evaluate a trained run: return, cost, violations and filter interventions per episode."


def configure(parser: argparse.ArgumentParser) -> None:
    """Add eval's flags."""
    parser.add_argument("run_dir", type=Path, help="a directory written by 'resdob train'")
    parser.add_argument("--episodes", type=int, default=5, help="episodes to run (default: 5)")
    parser.add_argument("--video", type=Path, default=None, help="record the first episode (.gif or .mp4)")
    parser.add_argument("--checkpoint", type=Path, default=None, help="checkpoint file (default: RUN_DIR/last.pt)")
    parser.add_argument("--seed", type=int, default=12345, help="seed of the evaluation episodes")
    parser.add_argument(
        "--out", type=Path, default=None, help="folder for eval.json and episodes.csv (default: RUN_DIR/eval)"
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Evaluate and print a short report."""
    from resdob.app.evaluation import EVAL_DIR, evaluate, save_report

    rep = evaluate(args.run_dir, episodes=args.episodes, seed=args.seed, video=args.video, checkpoint=args.checkpoint)
    rep["files"] = save_report(rep, args.out or args.run_dir / EVAL_DIR)
    print(
        f"resdob eval: {rep['env_id']} · {rep['method']} · checkpoint epoch {rep['checkpoint_epoch']} "
        f"({rep['checkpoint_steps']} steps) · {rep['episodes']} episodes"
    )
    print(
        f"return {rep['return']:.3f} ± {rep['return_std']:.3f}   cost {rep['cost']:.2f}   "
        f"violations {rep['violations']:.1f} steps/episode   interventions {rep['interventions']:.1f} steps/episode "
        f"({100 * rep['intervention_rate']:.1f} %)   infeasible {rep['infeasible']:.1f}"
    )
    if rep["video"]:
        print(f"video: {rep['video']}")
    print(f"report: {rep['files']['report']}  episodes: {rep['files']['episodes']}")
    return rep
