#!/usr/bin/env python3
"""Training throughput of this tree against an older commit, side by side on this machine.

The host's speed drifts 2–3× from day to day, so a steps/s figure is only
comparable with one measured in the same sitting. This script checks the
baseline commit out into a temporary directory (``git archive``: no worktree,
nothing of it is installed), then runs ``resdob train`` of the baseline and of
this tree in alternation (A B A B …, so slow drift hits both alike) with the same
arguments, and reports each side's median steps/s (the training loop's own
``steps_per_s``: epoch wall time, start-up excluded) and their ratio with its
per-round spread.

Usage::

    python ci/compare_throughput.py --baseline 9c660d9 --rounds 3 -- \\
        --robot point --task goal1 --method res-dob-cbf --steps 16000

Both sides run with the interpreter running this script (one virtual
environment for both). The last line of output is a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_RUN = "import sys; from resdob.app.cli import main; sys.argv[0] = 'resdob'; sys.exit(main())"


def _source_path(tree: Path, work: Path) -> str:
    """``PYTHONPATH`` under which ``tree``'s resdob imports (both layouts the project has had)."""
    meta = tomllib.loads((tree / "pyproject.toml").read_text())
    tool = meta.get("tool", {})
    mapping = tool.get("setuptools", {}).get("package-dir")
    if mapping:  # the old layout: setuptools package-dir mapping; mirror it with symlinks
        site = work / "site"
        for name, rel in sorted(mapping.items(), key=lambda kv: kv[0].count(".")):
            dest = site.joinpath(*name.split("."))
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.symlink_to((tree / rel).resolve(), target_is_directory=True)
        return str(site)
    roots = tool.get("hatch", {}).get("build", {}).get("dev-mode-dirs")
    if not roots:
        raise SystemExit(f"compare_throughput: cannot tell how {tree} lays out its sources")
    return os.pathsep.join(str(tree / r) for r in roots)


def _checkout(ref: str, work: Path) -> Path:
    tree = work / "tree"
    tree.mkdir()
    archive = work / "src.tar"
    with archive.open("wb") as fh:
        subprocess.run(["git", "-C", str(ROOT), "archive", ref], stdout=fh, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(tree, filter="data")
    return tree


def _train(pythonpath: str, args: list[str], out: Path) -> float:
    env = {**os.environ, "PYTHONPATH": pythonpath, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-c", _RUN, "train", *args, "--out", str(out), "--json"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    if proc.returncode != 0 or not lines:
        raise SystemExit(f"compare_throughput: {' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return float(json.loads(lines[-1])["steps_per_s"])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", required=True, help="git commit (or ref) to compare against")
    p.add_argument("--rounds", type=int, default=3, help="A/B rounds (≥ 1)")
    p.add_argument("--baseline-args", default=None, help="train arguments for the baseline if they differ")
    p.add_argument("train_args", nargs=argparse.REMAINDER, help="arguments of `resdob train` after `--`")
    a = p.parse_args()
    args = [x for x in a.train_args if x != "--"] if a.train_args else []
    base_args = a.baseline_args.split() if a.baseline_args else args
    if a.rounds < 1:
        p.error("--rounds must be ≥ 1")
    with tempfile.TemporaryDirectory(prefix="resdob-baseline-") as tmp:
        work = Path(tmp)
        base_path = _source_path(_checkout(a.baseline, work), work)
        new_path = _source_path(ROOT, work)
        base, new = [], []
        for k in range(a.rounds):
            base.append(_train(base_path, base_args, work / f"base{k}"))
            new.append(_train(new_path, args, work / f"new{k}"))
            print(f"round {k + 1}: baseline {base[-1]:.0f} steps/s, this tree {new[-1]:.0f} steps/s", flush=True)
    ratios = [n / b for b, n in zip(base, new, strict=True)]
    summary = {
        "baseline": a.baseline,
        "train_args": args,
        "baseline_args": base_args,
        "baseline_steps_per_s": base,
        "steps_per_s": new,
        "median_ratio": statistics.median(ratios),
        "ratio_range": [min(ratios), max(ratios)],
    }
    print(f"ratio {summary['median_ratio']:.2f}× (rounds {min(ratios):.2f}–{max(ratios):.2f}×)")
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
