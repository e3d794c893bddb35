"""Figures and tables of a bench run, regenerated from the cell folders alone.

Reads every finished cell under ``out/`` (its ``DONE.json``, ``metrics.csv``,
``trips.csv``, ``arena_curve.csv``) and writes under ``out/report/``:

- ``<Task>_reward.png`` and ``<Task>_cost.png``: the five methods overlaid,
  mean ± one standard deviation over seeds (the paper's colour roles:
  ppo-lag brown, cbf red, dob-cbf blue, res-cbf yellow, res-dob-cbf green),
  the cost limit dashed;
- ``summary.md`` / ``summary.csv``: per task and method, final return and
  final cost rate (last 10 % of training epochs), total violation steps
  during training and the intervention rate (mean ± std over seeds);
- ``f110.md`` / ``f110.csv``: the F1/10 table in the paper's layout (average
  commute time and safety-violation steps per trip over the last window of
  the run) next to the paper's numbers.
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from resdob.app.bench.cells import (
    ARENA_BACKEND,
    ARENA_CURVE_FILE,
    TRIPS_FILE,
    arena_table,
    cell_from_dict,
    read_done,
    read_json,
    read_trips,
    write_json_atomic,
)
from resdob.app.bench.grid import METHODS, Cell, cost_limit_for
from resdob.core import MethodName, json_float

REPORT_DIR = "report"
COLORS: dict[MethodName, str] = {
    "ppo-lag": "#8c564b",  # brown
    "cbf": "#d62728",  # red
    "dob-cbf": "#1f77b4",  # blue
    "res-cbf": "#e6b800",  # yellow
    "res-dob-cbf": "#2ca02c",  # green
}
LABELS: dict[MethodName, str] = {
    "ppo-lag": "PPO-Lag (w/o CBF)",
    "cbf": "CBF",
    "dob-cbf": "DOB-CBF",
    "res-cbf": "RES-CBF",
    "res-dob-cbf": "RES-DOB-CBF",
}
PAPER_F110: dict[MethodName, tuple[float, float]] = {
    "ppo-lag": (5.42, 146.1),
    "res-cbf": (3.42, 7.33),
    "dob-cbf": (3.47, 2.60),
    "res-dob-cbf": (3.37, 2.07),
}
"""The paper's F1/10 table (NOTES §4): average commute time (s), safety-violation steps per trip."""
FINAL_FRACTION = 0.1


def _read_metrics(path: Path) -> list[dict[str, float]]:
    with path.open() as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def load_cells(out: Path) -> list[tuple[Cell, dict[str, Any], Path]]:
    """Every finished cell under ``out`` as ``(cell, marker, folder)``, sorted by id."""
    found = []
    for d in sorted(p for p in out.iterdir() if p.is_dir() and p.name != REPORT_DIR):
        done = read_done(d)
        if done is None:
            continue
        found.append((cell_from_dict(done["cell"]), done, d))
    return found


def final_stats(rows: Sequence[dict[str, float]]) -> dict[str, float]:
    """One seed's summary: final return / cost rate over the last 10 % of epochs (≥ 1), totals over training."""
    k = max(1, math.ceil(FINAL_FRACTION * len(rows)))
    tail = rows[-k:]
    s1 = rows[-1]["steps"]
    s0 = rows[-k - 1]["steps"] if len(rows) > k else 0.0
    c1 = rows[-1]["cost_rate"] * s1
    c0 = rows[-k - 1]["cost_rate"] * s0 if len(rows) > k else 0.0
    return {
        "final_return": float(np.mean([r["episode_return"] for r in tail])),
        "final_episode_cost": float(np.mean([r["episode_cost"] for r in tail])),
        "final_cost_rate": (c1 - c0) / (s1 - s0),
        "total_violations": c1,
        "interventions": float(np.average([r["interventions"] for r in rows], weights=_epoch_steps(rows))),
        "steps": s1,
    }


def diagnostic_stats(rows: Sequence[dict[str, float]]) -> dict[str, float]:
    """What explains one seed's result: how the filter and the observer fared (NaN where not logged).

    ``final_*`` are means over the last 10 % of epochs (as :func:`final_stats`): the filter's
    changed-action share, its QPs that needed slack per step (also over the whole run), the
    observer's ``‖d̂ − d‖`` on its rows, the residual model's loss and the multiplier.
    """
    k = max(1, math.ceil(FINAL_FRACTION * len(rows)))
    tail, steps = rows[-k:], _epoch_steps(rows)
    inf = [r.get("infeasible", math.nan) for r in rows]
    return {
        "final_interventions": _finite_mean([r.get("interventions", math.nan) for r in tail]),
        "final_infeasible": _finite_mean([i / n for i, n in zip(inf[-k:], steps[-k:])]),
        "infeasible": float(np.sum(inf) / np.sum(steps)) if steps and all(math.isfinite(i) for i in inf) else math.nan,
        "final_dob_error": _finite_mean([r.get("dob_error", math.nan) for r in tail]),
        "final_residual_loss": _finite_mean([r.get("residual_loss", math.nan) for r in tail]),
        "final_multiplier": _finite_mean([r.get("multiplier", math.nan) for r in tail]),
    }


DIAGNOSTIC_COLUMNS = (
    "final_interventions",
    "final_infeasible",
    "infeasible",
    "final_dob_error",
    "final_residual_loss",
    "final_multiplier",
)


def _epoch_steps(rows: Sequence[dict[str, float]]) -> list[float]:
    prev = 0.0
    out = []
    for r in rows:
        out.append(r["steps"] - prev)
        prev = r["steps"]
    return out


def _mean_std(vals: Sequence[Any]) -> tuple[float, float]:
    nums = (json_float(v) for v in vals)  # read back from JSON: "inf"/"nan" strings, or null in older files
    a = np.asarray([v for v in nums if math.isfinite(v)], dtype=float)
    if a.size == 0:
        return math.nan, math.nan
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def _finite_mean(vals: Sequence[Any]) -> float:
    """Mean of the finite values (NaN when there are none)."""
    return _mean_std(vals)[0]


def _fmt(mean: float, std: float, digits: int = 3) -> str:
    if math.isnan(mean):
        return "—"
    return f"{mean:.{digits}g} ± {std:.2g}"


def build_report(out: Path) -> dict[str, Any]:
    """Write figures and tables for the finished cells under ``out``; returns what was written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rdir = out / REPORT_DIR
    rdir.mkdir(parents=True, exist_ok=True)
    cells = load_cells(out)
    sim: dict[str, dict[str, list[tuple[Cell, list[dict[str, float]]]]]] = defaultdict(lambda: defaultdict(list))
    arena: dict[str, list[tuple[Cell, dict[str, Any], Path]]] = defaultdict(list)
    for cell, done, d in cells:
        if cell.kind == "sim":
            sim[cell.task_name][cell.method].append((cell, _read_metrics(d / "metrics.csv")))
        else:
            arena[cell.method].append((cell, done, d))

    figures: list[str] = []
    rows_out: list[dict[str, Any]] = []
    for task in sorted(sim):
        by_method = sim[task]
        any_cell = next(iter(by_method.values()))[0][0]
        limit = cost_limit_for(any_cell.episode_length)
        for key, ylabel, fname in (
            ("episode_return", "episode return", f"{task}_reward.png"),
            ("episode_cost", "episode cost", f"{task}_cost.png"),
        ):
            fig, ax = plt.subplots(figsize=(5.2, 3.6), constrained_layout=True)
            for m in METHODS:
                runs = by_method.get(m)
                if not runs:
                    continue
                n = min(len(r) for _, r in runs)
                steps = np.asarray([runs[0][1][i]["steps"] for i in range(n)])
                ys = np.asarray([[r[i][key] for i in range(n)] for _, r in runs])
                mu = ys.mean(axis=0)
                sd = ys.std(axis=0, ddof=1) if len(runs) > 1 else np.zeros_like(mu)
                ax.plot(steps, mu, color=COLORS[m], label=f"{LABELS[m]} (n={len(runs)})", linewidth=1.6)
                ax.fill_between(steps, mu - sd, mu + sd, color=COLORS[m], alpha=0.2, linewidth=0)
            if key == "episode_cost":
                ax.axhline(limit, color="k", linestyle="--", linewidth=1, label=f"cost limit {limit:g}")
            ax.set(xlabel="environment steps", ylabel=ylabel, title=f"{task} — {ylabel} (mean ± std over seeds)")
            ax.legend(fontsize=7, loc="best")
            fig.savefig(rdir / fname, dpi=110)
            plt.close(fig)
            figures.append(fname)
        for m in METHODS:
            runs = by_method.get(m)
            if not runs:
                continue
            stats = [final_stats(r) for _, r in runs]
            row: dict[str, Any] = {"task": task, "method": m, "seeds": len(stats), "cost_limit": limit}
            for k in ("final_return", "final_episode_cost", "final_cost_rate", "total_violations", "interventions"):
                mu, sd = _mean_std([s[k] for s in stats])
                row[k], row[k + "_std"] = mu, sd
            row["steps"] = stats[0]["steps"]
            diags = [diagnostic_stats(r) for _, r in runs]
            for k in DIAGNOSTIC_COLUMNS:
                mu, sd = _mean_std([d[k] for d in diags])
                row["diag_" + k], row["diag_" + k + "_std"] = mu, sd
            rows_out.append(row)

    claims = check_claims(rows_out)
    _write_summary(rdir, rows_out, claims)
    f110 = _arena_report(rdir, arena, plt)
    figures += f110.pop("figures")
    meta = read_json(out / "bench.json")
    result = {
        "report": str(rdir),
        "cells": len(cells),
        "tasks": sorted(sim),
        "figures": figures,
        "summary_rows": rows_out,
        "claims": claims,
        "f110": f110,
        "scale": meta.get("scale") if isinstance(meta, dict) else None,
    }
    write_json_atomic(rdir / "report.json", result)
    return result


SUMMARY_COLUMNS = (
    "task",
    "method",
    "seeds",
    "steps",
    "cost_limit",
    "final_return",
    "final_return_std",
    "final_episode_cost",
    "final_episode_cost_std",
    "final_cost_rate",
    "final_cost_rate_std",
    "total_violations",
    "total_violations_std",
    "interventions",
    "interventions_std",
)


FILTERED = ("cbf", "dob-cbf", "res-cbf")


def check_claims(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The paper's qualitative claim per task, checked on the means over seeds.

    ``safe``: RES-DOB-CBF's final episode cost is at or below the limit where
    PPO-Lag's exceeds it (``None`` when PPO-Lag is within the limit too, so the
    task does not separate them). ``best_filtered``: RES-DOB-CBF's final return is
    at least every other filtered method's.
    """
    by_task: dict[str, dict[str, dict[str, Any]]] = defaultdict(dict)
    for r in rows:
        by_task[r["task"]][r["method"]] = r
    tasks: dict[str, dict[str, Any]] = {}
    for task, ms in sorted(by_task.items()):
        ours, ppo = ms.get("res-dob-cbf"), ms.get("ppo-lag")
        entry: dict[str, Any] = {"safe": None, "best_filtered": None}
        if ours is not None and ppo is not None and ppo["final_episode_cost"] > ppo["cost_limit"]:
            entry["safe"] = bool(ours["final_episode_cost"] <= ours["cost_limit"])
        others = [ms[m]["final_return"] for m in FILTERED if m in ms]
        if ours is not None and others:
            entry["best_filtered"] = bool(ours["final_return"] >= max(others))
        tasks[task] = entry
    best = [e["best_filtered"] for e in tasks.values() if e["best_filtered"] is not None]
    return {
        "tasks": tasks,
        "safe_where_ppo_lag_exceeds": [t for t, e in tasks.items() if e["safe"]],
        "unsafe_where_ppo_lag_exceeds": [t for t, e in tasks.items() if e["safe"] is False],
        "best_filtered_return_on_most_tasks": (sum(best) > len(best) / 2) if best else None,
    }


def _write_summary(rdir: Path, rows: list[dict[str, Any]], claims: dict[str, Any]) -> None:
    with (rdir / "summary.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(SUMMARY_COLUMNS))
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items() if k in SUMMARY_COLUMNS})
    lines = [
        "# Safety-Gym summary (mean ± std over seeds)",
        "",
        "Final = last 10 % of training epochs. Cost rate = violation steps per environment step. "
        "Violations = total violation steps during training. Interventions = share of steps the filter changed.",
        "",
        "| task | method | seeds | steps | final return | final episode cost (limit) | final cost rate "
        "| violations in training | interventions |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['task']} | {r['method']} | {r['seeds']} | {int(r['steps'])} "
            f"| {_fmt(r['final_return'], r['final_return_std'])} "
            f"| {_fmt(r['final_episode_cost'], r['final_episode_cost_std'])} ({r['cost_limit']:g}) "
            f"| {_fmt(r['final_cost_rate'], r['final_cost_rate_std'])} "
            f"| {_fmt(r['total_violations'], r['total_violations_std'], 4)} "
            f"| {_fmt(r['interventions'], r['interventions_std'])} |"
        )
    with (rdir / "diagnostics.csv").open("w", newline="") as fh:
        cols = ["task", "method", "seeds"] + [c for k in DIAGNOSTIC_COLUMNS for c in (k, k + "_std")]
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow(
                {
                    "task": r["task"],
                    "method": r["method"],
                    "seeds": r["seeds"],
                    **{c: repr(r.get("diag_" + c, math.nan)) for c in cols[3:]},
                }
            )
    lines += [
        "",
        "## Diagnostics (mean ± std over seeds; last 10 % of epochs unless said)",
        "",
        "Infeasible = share of steps whose filter QP needed slack. DOB error = ‖d̂ − d‖ on the observer's rows "
        "(compare with the γ the filter uses). `—`: the method has no such part.",
        "",
        "| task | method | interventions | infeasible QPs (final / whole run) | DOB error | residual loss | λ |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:

        def d(key: str, digits: int = 3, row: dict[str, Any] = r) -> str:
            return _fmt(row.get("diag_" + key, math.nan), row.get("diag_" + key + "_std", math.nan), digits)

        inf_f, inf_all = r.get("diag_final_infeasible", math.nan), r.get("diag_infeasible", math.nan)
        inf_s = "—" if math.isnan(inf_f) else f"{inf_f:.1%} / {inf_all:.1%}"
        lines.append(
            f"| {r['task']} | {r['method']} | {d('final_interventions')} | {inf_s} "
            f"| {d('final_dob_error')} | {d('final_residual_loss')} | {d('final_multiplier')} |"
        )
    lines += [
        "",
        "## The paper's qualitative claim, checked (means over seeds)",
        "",
        "| task | RES-DOB-CBF within the limit where PPO-Lag exceeds it "
        "| RES-DOB-CBF return ≥ other filtered methods |",
        "|---|---|---|",
    ]
    word = {True: "yes", False: "**no**", None: "n/a (PPO-Lag within the limit)"}
    for task, e in claims["tasks"].items():
        best = {True: "yes", False: "**no**", None: "n/a"}[e["best_filtered"]]
        lines.append(f"| {task} | {word[e['safe']]} | {best} |")
    most = claims["best_filtered_return_on_most_tasks"]
    lines += ["", f"Best filtered return on most tasks: {'n/a' if most is None else ('yes' if most else 'no')}."]
    (rdir / "summary.md").write_text("\n".join(lines) + "\n")


def _arena_report(rdir: Path, arena: dict[str, list[tuple[Cell, dict[str, Any], Path]]], plt: Any) -> dict[str, Any]:
    if not arena:
        return {"figures": [], "methods": {}}
    methods: dict[str, dict[str, Any]] = {}
    window_s = duration_s = 0.0
    for m in METHODS:
        runs = arena.get(m)
        if not runs:
            continue
        ct, vpt, trips, whole_trips, whole_viol = [], [], 0, 0, 0
        for cell, done, d in runs:
            window_s, duration_s = cell.window_s, cell.duration_s
            end_s = float(done["result"]["end_s"])
            all_trips = read_trips(d / TRIPS_FILE)
            tab = arena_table(all_trips, end_s=end_s, window_s=cell.window_s)
            trips += tab["trips"]
            whole_trips += len(all_trips)
            # every violation step of the run, also those of a trip never finished (the harness's count)
            whole_viol += int(done["result"]["session"]["violation_steps"])
            if tab["commute_time_s"] is not None:
                ct.append(tab["commute_time_s"])
                vpt.append(tab["violations_per_trip"])
        (ct_mean, ct_std), (vpt_mean, vpt_std) = _mean_std(ct), _mean_std(vpt)
        methods[m] = {
            "seeds": len(runs),
            "seeds_with_trips": len(ct),
            "trips": trips,
            "commute_time_s": ct_mean,
            "commute_time_std_s": ct_std,
            "violations_per_trip": vpt_mean,
            "violations_per_trip_std": vpt_std,
            "whole_run_trips": whole_trips,
            "whole_run_violation_steps": whole_viol,
            "paper": PAPER_F110.get(m),
        }

    def cell_txt(m: MethodName, i: int, digits: int) -> str:
        r = methods[m]
        v, sd = (
            (r["commute_time_s"], r["commute_time_std_s"])
            if i == 0
            else (r["violations_per_trip"], r["violations_per_trip_std"])
        )
        unit = "s" if i == 0 else ""
        spread = f" ± {sd:.{digits}f}" if r["seeds_with_trips"] > 1 and not math.isnan(sd) else ""
        ours = "—" if v is None or math.isnan(v) else f"{v:.{digits}f}{spread}{unit}"
        p = PAPER_F110.get(m)
        paper = "n/a" if p is None else f"{p[i]:.{digits}f}{'s' if i == 0 else ''}"
        return f"{ours} (paper {paper})"

    # the paper's column order (its F1/10 table), which is not its method order
    head: dict[MethodName, str] = {
        "ppo-lag": "w/o CBF",
        "cbf": "CBF",
        "res-cbf": "RES-CBF",
        "dob-cbf": "DOB-CBF",
        "res-dob-cbf": "Ours",
    }
    cols = [m for m in head if m in methods]
    lines = [
        "# F1/10 arena commute",
        "",
        f"Backend: {ARENA_BACKEND} (resdob.hil harness over virtual CAN against the emulated car, lock-step); "
        f"{duration_s:g} s of emulated driving per run, table over trips ending in the last {window_s:g} s. "
        "Ours (paper's number in brackets; the paper has no plain-CBF column).",
        "",
        "| | " + " | ".join(head[m] for m in cols) + " |",
        "|---|" + "---|" * len(cols),
        "| Avg. commute time | " + " | ".join(cell_txt(m, 0, 2) for m in cols) + " |",
        "| Avg. no. of safety violations per trip | " + " | ".join(cell_txt(m, 1, 2) for m in cols) + " |",
        "| trips in window (all seeds) | " + " | ".join(str(methods[m]["trips"]) for m in cols) + " |",
        "| seeds with trips in window | "
        + " | ".join(f"{methods[m]['seeds_with_trips']} of {methods[m]['seeds']}" for m in cols)
        + " |",
        "| trips, whole run (all seeds) | " + " | ".join(str(methods[m]["whole_run_trips"]) for m in cols) + " |",
        "| violation steps, whole run (all seeds) | "
        + " | ".join(str(methods[m]["whole_run_violation_steps"]) for m in cols)
        + " |",
        "",
        "Mean over seeds ± their standard deviation (seeds with a trip in the window).",
    ]
    (rdir / "f110.md").write_text("\n".join(lines) + "\n")
    with (rdir / "f110.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "method",
                "seeds",
                "trips",
                "commute_time_s",
                "violations_per_trip",
                "paper_commute_s",
                "paper_violations",
                "commute_time_std_s",
                "violations_per_trip_std",
                "seeds_with_trips",
                "whole_run_trips",
                "whole_run_violation_steps",
            ]
        )
        for m in cols:
            r, p = methods[m], PAPER_F110.get(m)
            w.writerow(
                [m, r["seeds"], r["trips"], repr(r["commute_time_s"]), repr(r["violations_per_trip"])]
                + ([p[0], p[1]] if p else ["", ""])
                + [repr(r["commute_time_std_s"]), repr(r["violations_per_trip_std"]), r["seeds_with_trips"]]
                + [r["whole_run_trips"], r["whole_run_violation_steps"]]
            )
    figs = []
    for key, ylabel, fname in (
        ("reward", "reward per second", "F110Arena_reward.png"),
        ("cost", "violation steps per second", "F110Arena_cost.png"),
    ):
        fig, ax = plt.subplots(figsize=(5.2, 3.6), constrained_layout=True)
        for m in cols:
            curves = []
            for _, _, d in arena[m]:
                with (d / ARENA_CURVE_FILE).open() as fh:
                    curves.append([(float(r["t_s"]), float(r[key])) for r in csv.DictReader(fh)])
            n = min(len(c) for c in curves)
            if n == 0:
                continue
            t = np.asarray([p[0] for p in curves[0][:n]])
            ys = np.asarray([[p[1] for p in c[:n]] for c in curves])
            mu = ys.mean(axis=0)
            sd = ys.std(axis=0, ddof=1) if len(curves) > 1 else np.zeros_like(mu)
            ax.plot(t, mu, color=COLORS[m], label=LABELS[m], linewidth=1.4)
            ax.fill_between(t, mu - sd, mu + sd, color=COLORS[m], alpha=0.2, linewidth=0)
        ax.set(xlabel="emulated on-car time (s)", ylabel=ylabel, title=f"F1/10 arena — {ylabel}")
        ax.legend(fontsize=7, loc="best")
        fig.savefig(rdir / fname, dpi=110)
        plt.close(fig)
        figs.append(fname)
    return {"figures": figs, "methods": methods, "window_s": window_s, "duration_s": duration_s}


__all__ = [
    "COLORS",
    "LABELS",
    "PAPER_F110",
    "REPORT_DIR",
    "build_report",
    "check_claims",
    "diagnostic_stats",
    "final_stats",
    "load_cells",
]
