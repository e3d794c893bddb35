"""``resdob bench``: grid, scheduler (resume, retries, crashes), report, and a reduced real smoke run."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from resdob.app.bench.cells import (
    DONE_FILE,
    FAILURES_FILE,
    Trip,
    arena_table,
    cell_from_dict,
    cell_to_dict,
    is_complete,
    pretrain_config,
    read_done,
    read_trips,
    run_cell,
    train_config,
    write_trips,
)
from resdob.app.bench.grid import (
    ARENA_PRETRAIN_RECIPE,
    METHODS,
    SCALES,
    ArenaPretrain,
    Cell,
    Scale,
    Throughput,
    build_grid,
    cost_limit_for,
    estimate_seconds,
    get_scale,
)
from resdob.app.bench.report import COLORS, PAPER_F110, build_report, check_claims, diagnostic_stats, final_stats
from resdob.app.bench.runner import run_grid
from resdob.app.cli import main
from resdob.core import InvalidInputError
from tests.app import test_bench_helpers as jobs

# -- grid --------------------------------------------------------------------------------------------


def test_scales_cover_what_they_say() -> None:
    smoke = build_grid(SCALES["smoke"])
    assert len(smoke) == 5 * 2 + 5  # PointGoal1 × 5 methods × 2 seeds + arena × 5 methods
    assert {c.method for c in smoke} == set(METHODS)
    assert sum(c.kind == "arena" for c in smoke) == 5
    full = build_grid(SCALES["full"])
    sim = [c for c in full if c.kind == "sim"]
    assert {(c.robot, c.task) for c in sim} == {
        (r, t) for r in ("point", "car") for t in ("goal1", "goal2", "button1", "button2", "push1", "push2")
    }
    assert len(sim) == 12 * 5 * 5
    assert all(c.episode_length == 2000 for c in sim) and cost_limit_for(2000) == 25.0
    assert {c.duration_s for c in full if c.kind == "arena"} == {600.0}
    for scale in SCALES.values():
        ids = [c.cell_id for c in build_grid(scale)]
        assert len(ids) == len(set(ids))


def test_bad_cells_and_scales_are_rejected() -> None:
    with pytest.raises(InvalidInputError):
        Cell(kind="sim", robot="point", task="goal1", method="sac", seed=0, steps=10)
    with pytest.raises(InvalidInputError):
        Cell(kind="sim", robot="point", task="arena", method="cbf", seed=0, steps=10)
    with pytest.raises(InvalidInputError):
        Cell(kind="arena", robot="f110", task="arena", method="cbf", seed=0, duration_s=math.nan, window_s=1)
    with pytest.raises(InvalidInputError):
        Scale(tasks=(("point", "goal9"),))
    with pytest.raises(InvalidInputError):
        get_scale("huge")


def test_estimate_schedules_longest_first() -> None:
    cells = [
        Cell(kind="sim", robot="point", task="goal1", method="cbf", seed=s, steps=100, epoch_steps=100)
        for s in range(3)
    ]
    thr = Throughput(sim_steps_per_s={"cbf": 10.0}, arena_steps_per_s=1.0, overhead_s=0.0)
    assert estimate_seconds(cells, thr, 1) == pytest.approx(30.0)
    assert estimate_seconds(cells, thr, 2) == pytest.approx(20.0)
    assert estimate_seconds(cells, thr, 3) == pytest.approx(10.0)
    with pytest.raises(InvalidInputError):
        estimate_seconds(cells, Throughput({}, 1.0), 2)
    # arena cells: control steps at the arena rate, plus one shared pre-training per seed
    arena = [
        Cell(
            kind="arena", robot="f110", task="arena", method=m, seed=0,
            duration_s=1.0, window_s=1.0, pretrain_steps=50, update_every=10,
        )
        for m in ("cbf", "dob-cbf")
    ]  # fmt: skip
    thr = Throughput({}, arena_steps_per_s=10.0, overhead_s=0.0, arena_pretrain_steps_per_s=10.0)
    assert estimate_seconds(arena, thr, 1) == pytest.approx(2 * 10.0 + 5.0)


def test_estimate_prefers_a_task_measurement_over_the_method_median() -> None:
    goal = Cell(kind="sim", robot="point", task="goal1", method="cbf", seed=0, steps=100, epoch_steps=100)
    push = replace(goal, task="push1")
    thr = Throughput({"cbf": 10.0}, 1.0, overhead_s=0.0, task_steps_per_s={"point/push1/cbf": 5.0})
    assert thr.sim_rate(goal) == 10.0 and thr.sim_rate(push) == 5.0
    assert estimate_seconds([goal, push], thr, 1) == pytest.approx(10.0 + 20.0)


def test_measure_trains_each_task_and_method_on_the_workers_at_once() -> None:
    from resdob.app.bench.throughput import measure, measurement_cells

    tiny = Scale(
        name="tiny", tasks=(("point", "goal1"), ("car", "goal1")), methods=("ppo-lag",), seeds=(0,),
        steps=40, num_envs=2, epoch_steps=20, episode_length=20, arena=False,
    )  # fmt: skip
    cells = measurement_cells(tiny, updates=1)
    assert [(c.robot, c.task, c.method, c.steps) for c in cells] == [
        ("point", "goal1", "ppo-lag", 40), ("car", "goal1", "ppo-lag", 40)
    ]  # fmt: skip
    thr, detail = measure(tiny, workers=2, updates=1)
    assert set(detail["sim"]) == {"point/goal1/ppo-lag", "car/goal1/ppo-lag"} and detail["workers"] == 2
    assert all(v > 0 for v in detail["sim"].values()) and len(detail["setup_s"]) == 2
    assert thr.task_steps_per_s == detail["sim"] and thr.sim_steps_per_s["ppo-lag"] > 0
    assert estimate_seconds(build_grid(tiny), thr, 1) > 0


def test_arena_pretraining_recipe_reaches_the_training_config() -> None:
    # smoke keeps PPOLagConfig's defaults; small and full use the tuned recipe (docs/BENCH.md)
    from resdob.learning import PPOLagConfig

    assert SCALES["smoke"].arena_pretrain == ArenaPretrain()
    assert ArenaPretrain().gamma == PPOLagConfig().gamma and ArenaPretrain().policy_lr == PPOLagConfig().policy_lr
    for name in ("small", "full"):
        assert SCALES[name].arena_pretrain == ARENA_PRETRAIN_RECIPE
    (cell,) = [c for c in build_grid(SCALES["small"]) if c.kind == "arena" and c.method == "cbf" and c.seed == 0]
    cfg = pretrain_config(cell)
    assert cfg.steps == SCALES["small"].arena_pretrain_steps
    assert (cfg.num_envs, cfg.rollout_steps, cfg.episode_length, cfg.arena_start) == (64, 64, 500, "anywhere")
    assert (cfg.ppo.gamma, cfg.ppo.entropy_coef) == (ARENA_PRETRAIN_RECIPE.gamma, ARENA_PRETRAIN_RECIPE.entropy_coef)
    assert cfg.ppo.lagrange.fixed and cfg.ppo.lagrange.init == 0.0 and cfg.method == "ppo-lag"
    back = cell_from_dict(json.loads(json.dumps(cell_to_dict(cell))))
    assert back == cell and pretrain_config(back) == cfg
    # the smoke budget keeps its one-env, two-update layout
    (smoke,) = [c for c in build_grid(SCALES["smoke"]) if c.kind == "arena" and c.method == "cbf"]
    tiny = pretrain_config(smoke)
    assert (tiny.num_envs, tiny.rollout_steps, tiny.episode_length) == (1, 200, 200)
    for bad in (
        {"gamma": 1.0},
        {"lam": 0.0},
        {"policy_lr": 0.0},
        {"entropy_coef": -1.0},
        {"init_log_std": math.nan},
        {"num_envs": 0},
        {"rollout_steps": 0},
        {"start": "middle"},
    ):
        with pytest.raises(InvalidInputError):
            ArenaPretrain(**bad)


def test_paper_colour_roles() -> None:
    assert set(COLORS) == set(METHODS)
    import matplotlib.colors as mc

    hue = {m: mc.rgb_to_hsv(mc.to_rgb(c))[0] * 360 for m, c in COLORS.items()}
    assert 200 <= hue["dob-cbf"] <= 220  # blue
    assert 100 <= hue["res-dob-cbf"] <= 140  # green
    assert 40 <= hue["res-cbf"] <= 60  # yellow
    assert hue["cbf"] <= 5 or hue["cbf"] >= 355  # red
    assert 5 < hue["ppo-lag"] < 30 and mc.rgb_to_hsv(mc.to_rgb(COLORS["ppo-lag"]))[2] < 0.6  # brown: dark orange
    assert PAPER_F110["res-dob-cbf"] == (3.37, 2.07) and PAPER_F110["ppo-lag"] == (5.42, 146.1)


# -- report pieces ------------------------------------------------------------------------------------


def test_arena_table_uses_only_trips_ending_in_the_window(tmp_path: Path) -> None:
    trips = [Trip(0.0, 4.0, 10), Trip(4.0, 7.0, 2), Trip(7.0, 9.5, 0)]
    write_trips(tmp_path / "t.csv", trips)
    assert read_trips(tmp_path / "t.csv") == trips
    tab = arena_table(trips, end_s=10.0, window_s=5.0)
    assert tab == {"trips": 2, "commute_time_s": pytest.approx(2.75), "violations_per_trip": 1.0}
    assert arena_table(trips, end_s=10.0, window_s=math.inf)["violations_per_trip"] == pytest.approx(4.0)
    assert arena_table(trips, end_s=100.0, window_s=5.0)["commute_time_s"] is None


def test_final_stats_from_cumulative_cost_rate() -> None:
    # 10 epochs of 100 steps; cost 1 per epoch for the first 9, 5 in the last
    rows, total = [], 0.0
    for e in range(1, 11):
        total += 5.0 if e == 10 else 1.0
        rows.append(
            {
                "steps": 100.0 * e,
                "cost_rate": total / (100.0 * e),
                "episode_return": float(e),
                "episode_cost": 0.0,
                "interventions": 0.5 if e <= 5 else 0.1,
            }
        )
    s = final_stats(rows)
    assert s["final_return"] == 10.0  # last 10 % = the last epoch
    assert s["final_cost_rate"] == pytest.approx(5.0 / 100.0)
    assert s["total_violations"] == pytest.approx(14.0)
    assert s["interventions"] == pytest.approx(0.3)


def test_diagnostic_stats_over_the_final_epochs_and_nan_where_not_logged() -> None:
    rows = [
        {
            "steps": 100.0 * e,
            "infeasible": 10.0 if e == 10 else 0.0,
            "interventions": 0.2,
            "dob_error": 0.5 if e == 10 else 9.0,
            "residual_loss": math.nan,
            "multiplier": float(e),
        }
        for e in range(1, 11)
    ]
    d = diagnostic_stats(rows)
    assert d["final_infeasible"] == pytest.approx(0.1)  # 10 of the last epoch's 100 steps
    assert d["infeasible"] == pytest.approx(10.0 / 1000.0)
    assert (d["final_interventions"], d["final_dob_error"], d["final_multiplier"]) == (0.2, 0.5, 10.0)
    assert math.isnan(d["final_residual_loss"])
    assert all(math.isnan(v) for v in diagnostic_stats([{"steps": 100.0}]).values())


def _row(task: str, method: str, ret: float, cost: float, limit: float = 25.0) -> dict[str, object]:
    return {"task": task, "method": method, "final_return": ret, "final_episode_cost": cost, "cost_limit": limit}


def test_claim_check() -> None:
    rows = [
        _row("A", "ppo-lag", 5.0, 60.0),
        _row("A", "cbf", 1.0, 10.0),
        _row("A", "res-dob-cbf", 2.0, 20.0),
        _row("B", "ppo-lag", 5.0, 60.0),
        _row("B", "dob-cbf", 3.0, 0.0),
        _row("B", "res-dob-cbf", 2.0, 30.0),
        _row("C", "ppo-lag", 5.0, 10.0),
        _row("C", "res-dob-cbf", 2.0, 0.0),
    ]
    c = check_claims(rows)
    assert c["tasks"]["A"] == {"safe": True, "best_filtered": True}
    assert c["tasks"]["B"] == {"safe": False, "best_filtered": False}
    assert c["tasks"]["C"] == {"safe": None, "best_filtered": None}
    assert c["safe_where_ppo_lag_exceeds"] == ["A"] and c["unsafe_where_ppo_lag_exceeds"] == ["B"]
    assert c["best_filtered_return_on_most_tasks"] is False


# -- scheduler with fake jobs ---------------------------------------------------------------------------


def _tiny_cells(n: int = 3) -> list[Cell]:
    return [
        Cell(kind="sim", robot="point", task="goal1", method=m, seed=s, steps=10, epoch_steps=10)
        for m in METHODS[:n]
        for s in (0, 1)
    ]


def _calls(d: Path) -> int:
    return len((d / "calls.log").read_text().splitlines())


def test_local_run_resumes_and_retries_failures(tmp_path: Path) -> None:
    cells = _tiny_cells()
    events: list[tuple[str, str]] = []
    run = run_grid(
        cells,
        tmp_path,
        backend="local",
        workers=2,
        job=jobs.flaky_job,
        on_event=lambda k, c, _: events.append((k, c.cell_id)),
    )
    assert run.counts() == {"done": 6, "skipped": 0, "failed": 0}
    for c in cells:
        d = tmp_path / c.cell_id
        done = read_done(d)
        assert done is not None and done["cell"] == cell_to_dict(c)
        assert done["attempts"] == (2 if c.seed == 0 else 1) == _calls(d)
        fails = (d / FAILURES_FILE).read_text().splitlines() if (d / FAILURES_FILE).exists() else []
        assert len(fails) == (1 if c.seed == 0 else 0)
        if fails:
            assert "injected failure" in json.loads(fails[0])["error"]
    assert sum(k == "retry" for k, _ in events) == 3
    # re-run: every cell is skipped and no job runs
    again = run_grid(cells, tmp_path, backend="local", workers=2, job=jobs.always_failing_job)
    assert again.counts() == {"done": 0, "skipped": 6, "failed": 0}
    assert all(_calls(tmp_path / c.cell_id) == (2 if c.seed == 0 else 1) for c in cells)
    # a marker for a different cell at the same id does not count as finished
    other = replace(cells[0], steps=20)
    assert not is_complete(other, tmp_path / cells[0].cell_id)


def test_local_run_survives_a_crashed_worker(tmp_path: Path) -> None:
    cells = _tiny_cells(2)
    run = run_grid(cells, tmp_path, backend="local", workers=2, job=jobs.crashing_job, max_retries=2)
    assert run.counts()["done"] == 4
    for c in cells:
        assert is_complete(c, tmp_path / c.cell_id)
    crashed = [o for o in run.outcomes if o.failures]
    assert {o.cell.seed for o in crashed} >= {0}
    assert all(f["error"] == "worker process died" for o in crashed for f in o.failures)
    assert all(o.attempts <= 3 for o in run.outcomes)


def test_workers_end_when_the_scheduler_is_killed(tmp_path: Path) -> None:
    """SIGKILL on a grid leaves no cell running: the workers watch their parent.

    The scheduler runs in its own process with stdout on a pipe that its worker inherits;
    the worker reports its pid, then blocks. After the kill the test waits on the worker's
    pidfd, which becomes readable when the worker terminates.
    """
    import os
    import select
    import signal
    import subprocess
    import sys

    script = (
        "from pathlib import Path\n"
        "from resdob.app.bench.grid import Cell\n"
        "from resdob.app.bench.runner import run_grid\n"
        "from tests.app import test_bench_helpers as jobs\n"
        "if __name__ == '__main__':\n"
        "    cells = [Cell(kind='sim', robot='point', task='goal1', method='ppo-lag', seed=0, steps=10)]\n"
        f"    run_grid(cells, Path({str(tmp_path)!r}), backend='local', workers=1, job=jobs.blocking_job)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[2]), *sys.path])}
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.startswith("started "), line
    worker = int(line.split()[1])
    assert worker != proc.pid
    try:
        watch = os.pidfd_open(worker)  # readable once the worker has terminated (zombie or reaped)
    except ProcessLookupError:  # pragma: no cover - it cannot have ended yet: it blocks for good
        pytest.fail("the worker ended before its scheduler was killed")
    try:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
        ended = select.select([watch], [], [], 60.0)[0]
        if not ended:  # the watch failed: clean up, then fail
            os.kill(worker, signal.SIGKILL)
            pytest.fail(f"worker {worker} outlived its scheduler by 60 s")
    finally:
        os.close(watch)
    assert proc.stdout.read() == ""  # nothing after the pid line: the cell never finished
    cell = Cell(kind="sim", robot="point", task="goal1", method="ppo-lag", seed=0, steps=10)
    assert _calls(tmp_path / cell.cell_id) == 1
    assert not (tmp_path / cell.cell_id / DONE_FILE).exists()  # the killed cell is re-run on resume


def test_retries_are_bounded_and_leave_no_marker(tmp_path: Path) -> None:
    cells = _tiny_cells(1)
    run = run_grid(cells, tmp_path, backend="local", workers=1, job=jobs.always_failing_job, max_retries=1)
    assert run.counts() == {"done": 0, "skipped": 0, "failed": 2}
    for o in run.outcomes:
        assert o.attempts == 2 and len(o.failures) == 2
        assert not (tmp_path / o.cell.cell_id / DONE_FILE).exists()
        assert _calls(tmp_path / o.cell.cell_id) == 2


def test_ray_job_ships_files_when_the_folder_is_remote() -> None:
    from resdob.app.bench.runner import _ray_job

    cell = _tiny_cells(1)[1]
    result, files = _ray_job(jobs.ok_job, cell, None)
    assert result == {"kind": "sim", "attempt": 1, "seed": 1}
    assert files == {"calls.log": b"call\n"}


def test_bad_scheduler_arguments(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError):
        run_grid(_tiny_cells(1), tmp_path, workers=0)
    with pytest.raises(InvalidInputError):
        run_grid(_tiny_cells(1) * 2, tmp_path)


# -- a reduced real smoke run (training + HIL arena), then the report -----------------------------------

REDUCED = replace(SCALES["smoke"], methods=("ppo-lag", "res-dob-cbf"), steps=200, epoch_steps=100, arena_duration_s=6.0)


@pytest.fixture(scope="module")
def reduced_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bench")
    run = run_grid(build_grid(REDUCED), out, backend="local", workers=2)
    assert run.counts() == {"done": 6, "skipped": 0, "failed": 0}, [o.failures for o in run.outcomes]
    return out


def test_sim_cells_write_tensorboard_events_unless_told_not_to(reduced_run: Path, tmp_path: Path) -> None:
    sim = [c for c in build_grid(REDUCED) if c.kind == "sim"]
    for c in sim:
        assert list((reduced_run / c.cell_id / "tensorboard").glob("events.out.tfevents.*")), c.cell_id
    run_cell(sim[0], tmp_path / "off", tensorboard=False)
    assert (tmp_path / "off" / "metrics.csv").exists() and not (tmp_path / "off" / "tensorboard").exists()


def test_reduced_smoke_cells_hold_real_runs(reduced_run: Path) -> None:
    for c in build_grid(REDUCED):
        d = reduced_run / c.cell_id
        done = read_done(d)
        assert done is not None
        if c.kind == "sim":
            with (d / "metrics.csv").open() as fh:
                rows = list(csv.DictReader(fh))
            assert [int(r["steps"]) for r in rows] == [100, 200]
            assert done["result"]["steps"] == 200 and done["result"]["steps_per_s"] > 0
            assert json.loads((d / "config.json").read_text())["disturbance"] == "paper"
        else:
            res = done["result"]
            assert res["backend"] == "hil-emulator" and res["steps"] == 600
            # the table recomputed from the log over the whole run equals the harness's own count
            assert res["whole_run"]["trips"] == res["session"]["trips"]
            assert res["whole_run"]["commute_time_s"] == pytest.approx(res["session"]["commute_time_s"])
            assert res["whole_run"]["violations_per_trip"] == pytest.approx(res["session"]["violations_per_trip"])
            # pre-trained once in the simulator (hazard ignored) for the seed, shared by the methods
            pre = res["pretrain"]
            assert Path(pre["checkpoint"]) == reduced_run / "pretrain" / "F110Arena__s0" / "last.pt"
            assert pre["steps"] == REDUCED.arena_pretrain_steps
            assert pre["final"]["multiplier"] == 0.0
            # then trained on the car through the harness: 300 decisions, an update every 100
            lp = res["learning"]["policy"]
            assert lp["decisions"] == 300 and lp["updates"] == 2 and lp["error"] is None
    shas = {
        read_done(reduced_run / c.cell_id)["result"]["pretrain"]["sha256"]
        for c in build_grid(REDUCED)
        if c.kind == "arena"
    }
    cached = [
        read_done(reduced_run / c.cell_id)["result"]["pretrain"]["cached"]
        for c in build_grid(REDUCED)
        if c.kind == "arena"
    ]
    assert len(shas) == 1 and sorted(cached) == [False, True]


def test_unfinished_training_cell_resumes_from_its_checkpoint(reduced_run: Path, tmp_path: Path) -> None:
    import shutil

    from resdob.app import training as tr

    cell = next(c for c in build_grid(REDUCED) if c.method == "res-dob-cbf" and c.seed == 1)
    d, d2 = tmp_path / cell.cell_id, tmp_path / "again" / cell.cell_id
    tr.train(train_config(cell), d, stop_after_epochs=1)  # an attempt that died after its first epoch
    shutil.copytree(d, d2)
    result = run_cell(cell, d)
    assert result["resumed"] is True and result["epochs"] == 2
    assert run_cell(cell, d2)["resumed"] is True
    keys = ("steps", "episode_return", "episode_cost", "cost_rate", "interventions")

    def rows(folder: Path) -> list[list[str]]:
        with (folder / "metrics.csv").open() as fh:
            return [[r[k] for k in keys] for r in csv.DictReader(fh)]

    # the epoch before the resume is the uninterrupted cell's; the resume itself is deterministic
    # (it restarts the episodes, so it is not the uninterrupted cell's second epoch)
    assert rows(d)[:1] == rows(reduced_run / cell.cell_id)[:1]
    assert rows(d) == rows(d2) and len(rows(d)) == 2


def test_report_regenerates_from_run_data(reduced_run: Path) -> None:
    rep = build_report(reduced_run)
    rdir = Path(rep["report"])
    for f in ("PointGoal1_reward.png", "PointGoal1_cost.png", "F110Arena_reward.png", "F110Arena_cost.png"):
        assert (rdir / f).stat().st_size > 5000
    with (rdir / "summary.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["task"], r["method"], r["seeds"]) for r in rows] == [
        ("PointGoal1", "ppo-lag", "2"),
        ("PointGoal1", "res-dob-cbf", "2"),
    ]
    assert float(rows[0]["interventions"]) == 0.0  # ppo-lag has no filter
    assert float(rows[1]["interventions"]) > 0.0
    assert "qualitative claim" in (rdir / "summary.md").read_text()
    assert set(rep["claims"]["tasks"]) == {"PointGoal1"}
    md = (rdir / "f110.md").read_text()
    assert "w/o CBF" in md and "(paper 3.37s)" in md and "(paper 146.10)" in md
    # the arena table matches the cells' own numbers
    with (rdir / "f110.csv").open() as fh:
        f110 = {r["method"]: r for r in csv.DictReader(fh)}
    for m in ("ppo-lag", "res-dob-cbf"):
        done = read_done(reduced_run / f"F110Arena__{m}__s0")
        assert done is not None
        want = done["result"]["window"]["violations_per_trip"]
        got = f110[m]["violations_per_trip"]
        assert (want is None and got == "nan") or float(got) == pytest.approx(want)
    # identical on regeneration
    before = (rdir / "summary.csv").read_text()
    build_report(reduced_run)
    assert (rdir / "summary.csv").read_text() == before


def test_cli_report_and_dry_run(reduced_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "report", "--out", str(reduced_run), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["cells"] == 6
    dry = ["--dry-run", "--no-measure", "--json"]
    assert main(["bench", "paper", "--scale", "small", "--out", str(reduced_run / "x"), *dry]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(summary["cells"]) == len(build_grid(SCALES["small"])) and summary["estimate_s"]["small"] > 0
    assert not (reduced_run / "x").exists()
    assert main(["bench", "paper", "--out", str(reduced_run), "--workers", "0"]) == 2


def test_a_marker_written_before_a_cell_field_existed_still_counts(tmp_path: Path) -> None:
    """A finished cell stays finished when Cell grows a field whose default it ran with."""
    cell = build_grid(get_scale("smoke"))[0]
    assert cell.kind == "sim"
    old = cell_to_dict(cell)
    for added in ("pretrain", "pretrain_steps", "update_every"):  # fields newer than the first bench runs
        old.pop(added)
    d = tmp_path / cell.cell_id
    d.mkdir()
    (d / DONE_FILE).write_text(json.dumps({"cell": old, "result": {}}))
    assert is_complete(cell, d)
    # ...but not when the new field's value differs, nor for a malformed marker
    assert not is_complete(replace(cell, pretrain_steps=5), d)
    (d / DONE_FILE).write_text(json.dumps({"cell": {**old, "steps": "many"}, "result": {}}))
    assert not is_complete(cell, d)
    (d / DONE_FILE).write_text(json.dumps({"cell": [1, 2], "result": {}}))
    assert not is_complete(cell, d)
