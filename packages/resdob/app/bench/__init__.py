"""``resdob bench paper``: the paper's experiment grid as independent, resumable cells (Ray or processes)."""

from resdob.app.bench.grid import SCALES, Cell, Scale, Throughput, build_grid, estimate_seconds, get_scale
from resdob.app.bench.report import build_report
from resdob.app.bench.runner import GridRun, ray_available, run_grid

__all__ = [
    "SCALES",
    "Cell",
    "GridRun",
    "Scale",
    "Throughput",
    "build_grid",
    "build_report",
    "estimate_seconds",
    "get_scale",
    "ray_available",
    "run_grid",
]
