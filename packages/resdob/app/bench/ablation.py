"""``resdob bench ablation``: the learning settings compared on the same seeds, curves and table.

Each variant is a set of overrides of the training defaults; every variant runs
every method and seed with the same task, disturbance and budget, so the runs
differ only in the settings named. ``old`` is the loop and PPO-Lagrangian as
they were before issue 15 (the Drake envs, 4 of them, epoch = one 1000-step
episode per env, minibatch 256 × 10 passes, plain
gradient ascent on λ from 0, A_r − λ·A_c normalised once, no reward scaling,
float64 networks, critic heads at gain 1, separate policy and critic steps);
``new`` is the defaults (PID Lagrangian), ``new-adam`` the
same with OmniSafe's Adam rule. Each run is an ordinary run directory
(``OUT/<variant>/<method>/seed<S>``); finished ones are skipped, so an
interrupted ablation continues where it stopped.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from resdob.core import InvalidInputError, MethodName, json_dumps

VARIANTS: dict[str, dict[str, Any]] = {
    "old": {
        "backend": "drake",
        "num_envs": 4,
        "rollout_steps": 1000,
        "ppo": {
            "minibatch_size": 256,
            "update_epochs": 10,
            "separate_advantages": False,
            "scale_rewards": False,
            "float32": False,
            "critic_init_gain": 1.0,
            "fused_update": False,
            "lagrange": {"method": "gradient", "init": 0.0},
        },
    },
    "new": {},
    "new-adam": {"ppo": {"lagrange": {"method": "adam"}}},
    "new-gradient": {"ppo": {"lagrange": {"method": "gradient", "init": 0.0}}},
    "new-no-reward-scaling": {"ppo": {"scale_rewards": False}},
    "new-combined-advantages": {"ppo": {"separate_advantages": False}},
    "new-minibatch-64": {"ppo": {"minibatch_size": 64, "update_epochs": 10}},
    "new-drake": {"backend": "drake"},
}
"""Overrides of the :class:`~resdob.app.training.TrainConfig` defaults, by variant name (``new``: none)."""

ABLATION_FILE = "ablation.json"
CURVES_FILE = "ablation.png"


def _override(obj: Any, changes: dict[str, Any]) -> Any:
    out = {}
    for k, v in changes.items():
        out[k] = _override(getattr(obj, k), v) if isinstance(v, dict) else v
    return dataclasses.replace(obj, **out)


def variant_config(variant: str, *, method: MethodName, seed: int, steps: int) -> Any:
    """The :class:`~resdob.app.training.TrainConfig` of one ablation run (PointGoal1, paper disturbances)."""
    from resdob.app.training import TrainConfig

    if variant not in VARIANTS:
        raise InvalidInputError(f"unknown ablation variant {variant!r}; known: {', '.join(VARIANTS)}")
    base = TrainConfig(method=method, seed=seed, steps=steps, disturbance="paper")
    return _override(base, VARIANTS[variant])


@dataclass(frozen=True)
class AblationRun:
    """One cell: variant × method × seed."""

    variant: str
    method: MethodName
    seed: int
    steps: int

    def folder(self, out: Path) -> Path:
        """Its run directory."""
        return out / self.variant / self.method / f"seed{self.seed}"


def _run_one(run: AblationRun, out: Path) -> str:
    from resdob.app.threads import limit_blas_threads
    from resdob.app.training import SUMMARY_FILE, read_metrics, summarise, train

    limit_blas_threads(1)
    d = run.folder(out)
    if (d / SUMMARY_FILE).exists():
        return str(d)
    cfg = variant_config(run.variant, method=run.method, seed=run.seed, steps=run.steps)
    train(cfg, d, tensorboard=False)
    (d / SUMMARY_FILE).write_text(json_dumps(summarise(read_metrics(d / "metrics.csv")), indent=2))
    return str(d)


def run_ablation(
    out: Path,
    *,
    variants: Sequence[str],
    methods: Sequence[MethodName],
    seeds: Sequence[int],
    steps: int,
    workers: int = 2,
) -> dict[str, Any]:
    """Run (or finish) every variant × method × seed, then write the table and the curves."""
    for v in variants:
        if v not in VARIANTS:
            raise InvalidInputError(f"unknown ablation variant {v!r}; known: {', '.join(VARIANTS)}")
    if not seeds or steps < 1 or workers < 1:
        raise InvalidInputError("ablation: need seeds, steps ≥ 1 and workers ≥ 1")
    runs = [AblationRun(v, m, s, steps) for m in methods for s in seeds for v in variants]
    out.mkdir(parents=True, exist_ok=True)
    if workers == 1:
        for r in runs:
            _run_one(r, out)
    else:
        from resdob.app.bench.runner import spawn_pool

        with spawn_pool(workers) as ex:
            list(ex.map(_run_one, runs, [out] * len(runs)))
    return report(out, variants=variants, methods=methods, seeds=seeds)


def _final(rows: list[dict[str, float]], key: str, frac: float = 0.2) -> float:
    """Mean of ``key`` over the last ``frac`` of a run's epochs (at least one)."""
    tail = rows[-max(1, math.ceil(len(rows) * frac)) :]
    return float(np.mean([r[key] for r in tail]))


def report(
    out: Path, *, variants: Sequence[str], methods: Sequence[MethodName], seeds: Sequence[int]
) -> dict[str, Any]:
    """The table (final return and cost, mean ± std over seeds) and the curves, from the run directories."""
    from resdob.app.training import read_metrics

    table: dict[str, Any] = {}
    curves: dict[tuple[str, str], list[list[dict[str, float]]]] = {}
    for m in methods:
        for v in variants:
            per_seed = []
            for s in seeds:
                path = AblationRun(v, m, s, 0).folder(out) / "metrics.csv"
                if path.exists():
                    per_seed.append(read_metrics(path))
            if not per_seed:
                continue
            curves[(v, m)] = per_seed
            rets = [_final(r, "episode_return") for r in per_seed]
            costs = [_final(r, "episode_cost") for r in per_seed]
            lams = [_final(r, "multiplier") for r in per_seed]
            table[f"{v}/{m}"] = {
                "variant": v,
                "method": m,
                "seeds": len(per_seed),
                "steps": int(per_seed[0][-1]["steps"]),
                "return": float(np.mean(rets)),
                "return_std": float(np.std(rets)),
                "cost": float(np.mean(costs)),
                "cost_std": float(np.std(costs)),
                "multiplier": float(np.mean(lams)),
                "per_seed_return": rets,
                "per_seed_cost": costs,
                "wall_s": float(np.mean([sum(r["wall_s"] for r in rows) for rows in per_seed])),
            }
    result = {"final": "mean over the last 20 % of epochs, then over seeds (± std over seeds)", "runs": table}
    (out / ABLATION_FILE).write_text(json_dumps(result, indent=2, sort_keys=True))
    _plot(curves, out / CURVES_FILE, methods)
    result["curves"] = str(out / CURVES_FILE)
    result["table"] = str(out / ABLATION_FILE)
    return result


def _plot(curves: dict[tuple[str, str], list[list[dict[str, float]]]], path: Path, methods: Sequence[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [m for m in methods if any(k[1] == m for k in curves)]
    if not methods:
        return
    fig, axes = plt.subplots(len(methods), 2, figsize=(10, 3.2 * len(methods)), squeeze=False, constrained_layout=True)
    color = {v: f"C{i}" for i, v in enumerate(dict.fromkeys(k[0] for k in curves))}  # one colour per variant
    for row, m in zip(axes, methods):
        for (v, mm), runs in curves.items():
            if mm != m:
                continue
            n = min(len(r) for r in runs)
            steps = [runs[0][i]["steps"] for i in range(n)]
            for ax, key in zip(row, ("episode_return", "episode_cost")):
                y = np.array([[r[i][key] for i in range(n)] for r in runs])
                ax.plot(steps, y.mean(axis=0), label=v, color=color[v])
                ax.fill_between(steps, y.min(axis=0), y.max(axis=0), alpha=0.15, color=color[v])
        row[0].set(title=f"{m}: episode return", xlabel="environment steps")
        row[1].set(title=f"{m}: episode cost", xlabel="environment steps")
        row[1].axhline(25.0, color="k", linestyle="--", linewidth=1)
        row[0].legend(fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def format_table(result: dict[str, Any]) -> list[str]:
    """Markdown rows of the table."""
    lines = [
        "| variant | method | seeds | steps | return | episode cost | λ | wall s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in result["runs"].values():
        lines.append(
            f"| {r['variant']} | {r['method']} | {r['seeds']} | {r['steps']} "
            f"| {r['return']:.2f} ± {r['return_std']:.2f} "
            f"| {r['cost']:.1f} ± {r['cost_std']:.1f} | {r['multiplier']:.3f} | {r['wall_s']:.0f} |"
        )
    return lines


__all__ = ["VARIANTS", "AblationRun", "format_table", "report", "run_ablation", "variant_config"]
