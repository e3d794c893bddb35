"""A two-worker local Ray run of the smoke grid (really on Ray), resumed, and the same results as processes."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path

import pytest

from resdob.app.bench.cells import FAILURES_FILE, is_complete, read_done, run_cell
from resdob.app.bench.grid import SCALES, Cell, build_grid
from resdob.app.bench.report import build_report
from resdob.app.bench.runner import run_grid
from tests.app import test_bench_helpers as jobs

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'resdob[ray]'): the Ray backend is untested")

DETERMINISTIC = ("epoch", "steps", "episodes", "episode_return", "episode_cost", "cost_rate", "interventions")


def _metrics(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return [{k: r[k] for k in DETERMINISTIC} for r in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    """One local two-CPU Ray instance for the module (the runner joins it instead of starting its own)."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


def test_ray_retries_a_crashed_worker(local_ray: None, tmp_path: Path) -> None:
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(jobs)  # Ray workers do not have the tests folder on their path
    try:
        cells = [
            Cell(kind="sim", robot="point", task="goal1", method=m, seed=s, steps=10, epoch_steps=10)
            for m in ("cbf", "res-cbf")
            for s in (0, 1)
        ]
        run = run_grid(cells, tmp_path, backend="ray", workers=2, job=jobs.crashing_job)
        assert ray.is_initialized()  # the runner used the caller's instance and left it running
    finally:
        cloudpickle.unregister_pickle_by_value(jobs)
    assert run.counts() == {"done": 4, "skipped": 0, "failed": 0}
    for o in run.outcomes:
        if o.cell.seed == 0:
            assert o.attempts == 2 and len(o.failures) == 1
            assert "WorkerCrashed" in o.failures[0]["error"] or "died" in o.failures[0]["detail"]
            assert (tmp_path / o.cell.cell_id / FAILURES_FILE).is_file()
        else:
            assert o.attempts == 1 and not o.failures
        assert is_complete(o.cell, tmp_path / o.cell.cell_id)


def test_two_worker_local_ray_smoke_grid(local_ray: None, tmp_path: Path) -> None:
    cells = build_grid(SCALES["smoke"])
    out = tmp_path / "ray"
    run = run_grid(cells, out, backend="ray", workers=2)
    assert run.counts() == {"done": len(cells), "skipped": 0, "failed": 0}, [o.failures for o in run.outcomes]
    assert all(read_done(out / c.cell_id)["backend"] == "ray" for c in cells)  # type: ignore[index]
    again = run_grid(cells, out, backend="ray", workers=2)
    assert again.counts() == {"done": 0, "skipped": len(cells), "failed": 0}
    rep = build_report(out)
    assert {"PointGoal1_reward.png", "PointGoal1_cost.png", "F110Arena_cost.png"} <= set(rep["figures"])
    assert len(rep["summary_rows"]) == 5 and set(rep["f110"]["methods"]) == {
        "ppo-lag",
        "cbf",
        "dob-cbf",
        "res-cbf",
        "res-dob-cbf",
    }
    # the same cell run in this process gives the same training data (every cell is seeded)
    cell = next(c for c in cells if c.method == "res-dob-cbf" and c.seed == 1)
    local = tmp_path / "local" / cell.cell_id
    run_cell(cell, local)
    assert _metrics(local / "metrics.csv") == _metrics(out / cell.cell_id / "metrics.csv")
    arena = next(c for c in cells if c.kind == "arena" and c.method == "dob-cbf")
    run_cell(arena, tmp_path / "local" / arena.cell_id)
    assert (tmp_path / "local" / arena.cell_id / "trips.csv").read_text() == (
        out / arena.cell_id / "trips.csv"
    ).read_text()
    assert is_complete(cell, out / cell.cell_id)
