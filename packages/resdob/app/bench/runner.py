"""Scheduling the grid's cells: Ray (a cluster or a local instance) or local processes.

Both schedulers run the same job, :func:`resdob.app.bench.cells.run_cell`, so a
grid gives the same results either way (every cell is seeded). The scheduler,
not the job, writes a cell's completion marker, atomically and last; a re-run
skips every cell whose marker matches (resume). A cell whose job raises, or
whose worker process dies, is retried up to ``max_retries`` times; every
failure is appended to the cell's ``failures.jsonl`` and returned.

Local processes: a :class:`~concurrent.futures.ProcessPoolExecutor` (spawned
workers) with at most ``workers`` cells in flight, so a worker that dies
(``BrokenProcessPool``) is charged to exactly the cells that were running;
the pool is then rebuilt. Workers exit when the scheduler's process dies
(:func:`spawn_pool`), so a killed grid leaves no cell running unseen. Ray:
one task per cell (``num_cpus=1``, Ray's own retries off so every failure is
seen and recorded here); the task returns the cell folder's files, which the
driver writes under ``--out`` — so a cluster without a shared filesystem
works too.
"""

from __future__ import annotations

import concurrent.futures as cf
import datetime as dt
import multiprocessing as mp
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from resdob.app.bench.cells import (
    DONE_FILE,
    FAILURES_FILE,
    cell_to_dict,
    is_complete,
    run_cell,
    write_json_atomic,
)
from resdob.app.bench.grid import Cell
from resdob.core import InvalidInputError, json_dumps

Job = Callable[[Cell, Path], dict[str, Any]]
Backend = Literal["ray", "local"]


@dataclass
class CellOutcome:
    """What happened to one cell in one grid run."""

    cell: Cell
    status: Literal["done", "skipped", "failed"]
    attempts: int = 0
    failures: list[dict[str, Any]] = field(default_factory=list)
    result: dict[str, Any] | None = None


@dataclass
class GridRun:
    """Outcome of :func:`run_grid`."""

    backend: Backend
    workers: int
    wall_s: float
    outcomes: list[CellOutcome]

    @property
    def failed(self) -> list[CellOutcome]:
        """Cells that failed every attempt."""
        return [o for o in self.outcomes if o.status == "failed"]

    def counts(self) -> dict[str, int]:
        """Cells by status."""
        out = {"done": 0, "skipped": 0, "failed": 0}
        for o in self.outcomes:
            out[o.status] += 1
        return out


def ray_available() -> bool:
    """Whether Ray can be imported."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def run_grid(
    cells: Sequence[Cell],
    out: Path,
    *,
    backend: Backend = "local",
    workers: int = 2,
    ray_address: str | None = None,
    max_retries: int = 2,
    job: Job = run_cell,
    on_event: Callable[[str, Cell, dict[str, Any]], None] | None = None,
) -> GridRun:
    """Run every unfinished cell of ``cells`` under ``out/<cell-id>/``.

    Args:
        cells: The grid.
        out: Output folder (created).
        backend: ``ray`` or ``local`` (processes).
        workers: Cells run at once (local processes; a local Ray instance's CPUs).
        ray_address: Join this Ray cluster instead of starting a local instance.
        max_retries: Retries of a failed cell (attempts = 1 + max_retries).
        job: The function run per cell (tests inject failing ones); must be picklable.
        on_event: Called with ``("start"|"done"|"skipped"|"retry"|"failed", cell, info)``.
    """
    if workers < 1 or max_retries < 0:
        raise InvalidInputError("run_grid: workers must be ≥ 1 and max_retries ≥ 0")
    ids = [c.cell_id for c in cells]
    if len(set(ids)) != len(ids):
        raise InvalidInputError("run_grid: duplicate cells in the grid")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    outcomes = {c.cell_id: CellOutcome(c, "failed") for c in cells}
    todo: list[Cell] = []
    for c in cells:
        if is_complete(c, out / c.cell_id):
            outcomes[c.cell_id].status = "skipped"
            if on_event:
                on_event("skipped", c, {})
        else:
            todo.append(c)
    state = _State(out, outcomes, max_retries, on_event)
    if todo:
        if backend == "ray":
            _run_ray(todo, state, job, workers, ray_address)
        elif backend == "local":
            _run_local(todo, state, job, workers)
        else:
            raise InvalidInputError(f"run_grid: unknown backend {backend!r}")
    return GridRun(backend, workers, time.perf_counter() - t0, [outcomes[i] for i in ids])


class _State:
    """Bookkeeping shared by both schedulers: markers, failures, retries."""

    def __init__(
        self,
        out: Path,
        outcomes: dict[str, CellOutcome],
        max_retries: int,
        on_event: Callable[[str, Cell, dict[str, Any]], None] | None,
    ) -> None:
        self.out = out
        self.outcomes = outcomes
        self.max_retries = max_retries
        self.on_event = on_event

    def started(self, cell: Cell) -> None:
        o = self.outcomes[cell.cell_id]
        o.attempts += 1
        if self.on_event:
            self.on_event("start", cell, {"attempt": o.attempts})

    def succeeded(self, cell: Cell, result: dict[str, Any], backend: str) -> None:
        o = self.outcomes[cell.cell_id]
        o.status, o.result = "done", result
        cell_dir = self.out / cell.cell_id
        cell_dir.mkdir(parents=True, exist_ok=True)
        marker = {
            "cell": cell_to_dict(cell),
            "result": result,
            "attempts": o.attempts,
            "failures": len(o.failures),
            "backend": backend,
            "finished_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        }
        write_json_atomic(cell_dir / DONE_FILE, marker)  # last: the cell counts as finished from here on
        if self.on_event:
            self.on_event("done", cell, result)

    def failed(self, cell: Cell, error: str, detail: str) -> bool:
        """Record a failed attempt; returns whether to retry."""
        o = self.outcomes[cell.cell_id]
        rec = {
            "attempt": o.attempts,
            "error": error,
            "detail": detail[-4000:],
            "utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        }
        o.failures.append(rec)
        cell_dir = self.out / cell.cell_id
        cell_dir.mkdir(parents=True, exist_ok=True)
        with (cell_dir / FAILURES_FILE).open("a") as fh:
            fh.write(json_dumps(rec) + "\n")
        retry = o.attempts <= self.max_retries
        o.status = "failed"
        if self.on_event:
            self.on_event("retry" if retry else "failed", cell, rec)
        return retry


# -- local processes ---------------------------------------------------------------------------------


def _exit_with_parent() -> None:
    """Pool initializer: end this worker as soon as the process that spawned it is gone.

    A pool's workers only notice a dead parent when they ask for the next task, which
    for a grid cell can be an hour away; meanwhile they hold cores and write into a run
    folder nobody schedules. The parent's sentinel becomes ready when it exits, however
    it exits (SIGKILL included), so a thread waits on it instead of polling.
    """
    import os
    import threading
    from multiprocessing.connection import wait

    parent = mp.parent_process()
    if parent is None:  # not a spawned child: nothing to watch
        return

    def watch() -> None:
        wait([parent.sentinel])
        os._exit(70)  # EX_SOFTWARE: no atexit, no flush into a folder the scheduler no longer owns

    threading.Thread(target=watch, name="resdob-parent-watch", daemon=True).start()


def spawn_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A pool of ``workers`` fresh interpreters that end with the calling process.

    Spawned, not forked: no inherited torch/BLAS thread state. Every local pool of the
    benchmarks (grid, ablation, throughput) comes from here.
    """
    return cf.ProcessPoolExecutor(
        max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_exit_with_parent
    )


def _local_job(job: Job, cell: Cell, cell_dir: str) -> dict[str, Any]:
    return job(cell, Path(cell_dir))


def _run_local(todo: list[Cell], state: _State, job: Job, workers: int) -> None:
    queue = list(todo)
    pools = [spawn_pool(workers)]
    running: dict[cf.Future[dict[str, Any]], Cell] = {}
    try:
        while queue or running:
            while queue and len(running) < workers:
                cell = queue[0]
                try:
                    fut = pools[-1].submit(_local_job, job, cell, str(state.out / cell.cell_id))
                except cf.process.BrokenProcessPool:
                    # a worker died: the cells that ran on this pool fail below; go on with a fresh pool
                    pools.append(spawn_pool(workers))
                    continue
                queue.pop(0)
                state.started(cell)
                running[fut] = cell
            finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
            for fut in finished:
                cell = running.pop(fut)
                try:
                    result = fut.result()
                except cf.process.BrokenProcessPool as err:
                    if state.failed(cell, "worker process died", repr(err)):
                        queue.append(cell)
                except Exception as err:  # any job error is recorded and retried
                    if state.failed(cell, f"{type(err).__name__}: {err}", _trace(err)):
                        queue.append(cell)
                else:
                    state.succeeded(cell, result, "local")
    finally:
        for pool in pools:
            pool.shutdown(wait=True, cancel_futures=True)


def _trace(err: BaseException) -> str:
    return "".join(traceback.format_exception(type(err), err, err.__traceback__))


# -- Ray -----------------------------------------------------------------------------------------------


def _ray_job(job: Job, cell: Cell, cell_dir: str | None) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Run in a Ray worker: into ``cell_dir`` when the driver's folder is reachable, else a temp folder
    whose files are returned to the driver."""
    if cell_dir is not None and Path(cell_dir).parent.is_dir():
        return job(cell, Path(cell_dir)), {}
    tmp = Path(tempfile.mkdtemp(prefix="resdob-bench-"))
    try:
        result = job(cell, tmp / cell.cell_id)
        files = {
            str(p.relative_to(tmp / cell.cell_id)): p.read_bytes()
            for p in sorted((tmp / cell.cell_id).rglob("*"))
            if p.is_file()
        }
        return result, files
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _run_ray(todo: list[Cell], state: _State, job: Job, workers: int, address: str | None) -> None:
    try:
        import ray
    except ImportError as err:
        raise InvalidInputError("Ray is not installed (pip install 'resdob[ray]'); use --no-ray") from err
    from ray.exceptions import RayError

    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1, max_retries=0)(_ray_job)
    # on a cluster the driver's folder may not exist on the worker's node: ship the files back
    local = not address
    try:
        queue = list(todo)
        running: dict[Any, Cell] = {}
        limit = workers if local else max(workers, int(ray.cluster_resources().get("CPU", workers)))
        while queue or running:
            while queue and len(running) < limit:
                cell = queue.pop(0)
                state.started(cell)
                ref = remote.remote(job, cell, str(state.out / cell.cell_id) if local else None)
                running[ref] = cell
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                cell = running.pop(ref)
                try:
                    result, files = ray.get(ref)
                except RayError as err:
                    cause = getattr(err, "cause", None)
                    msg = f"{type(cause).__name__}: {cause}" if cause is not None else f"{type(err).__name__}"
                    if state.failed(cell, msg, str(err)):
                        queue.append(cell)
                    continue
                cell_dir = state.out / cell.cell_id
                for rel, data in files.items():
                    dest = cell_dir / rel
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    dest.write_bytes(data)
                state.succeeded(cell, result, "ray")
    finally:
        if started_here:
            ray.shutdown()


__all__ = ["Backend", "CellOutcome", "GridRun", "Job", "ray_available", "run_grid"]
