"""The smaller frictions of issue 19: typo suggestions, a fast ``--help``, eval's files, the bar's
last phases, and the dry run's estimate table."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from resdob.app.cli import main
from resdob.app.commands.bench_cmd import estimate_worker_counts, format_estimates
from resdob.app.training import train
from tests.learning.toy_env import tiny_config, toy_env, toy_layer


@pytest.mark.parametrize(
    ("argv", "hint"),
    [
        (["trian"], "did you mean 'train'?"),
        (["eval", "x", "--episods", "2"], "--episods (did you mean '--episodes'?)"),
        (["train", "--method", "res-dob"], "did you mean 'res-dob-cbf'"),
        (["hil", "rn"], "did you mean 'run'?"),
        (["bench", "paper", "--out", "x", "--dry-rn"], "did you mean '--dry-run'?"),
    ],
)
def test_typo_gets_one_line_with_a_suggestion_and_exit_2(argv, hint, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "error:" in err[0] and hint in err[0]
    assert "--help" in err[1] and "usage:" not in "\n".join(err)


def test_unrelated_word_gets_no_suggestion(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["zzzzqqq"])
    assert "did you mean" not in capsys.readouterr().err


def test_top_level_help_does_not_import_the_training_stack() -> None:
    code = (
        "import sys\n"
        "from resdob.app.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "print('torch' in sys.modules, 'resdob.app.training' in sys.modules, file=sys.stderr)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert out.stderr.strip().splitlines()[-1] == "False False"
    for name in ("train", "eval", "bench", "perf", "hil", "verify"):
        assert name in out.stdout  # every subcommand still listed with its help


def test_subcommand_help_still_lists_its_options(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["train", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--no-tensorboard" in out and "--safety-dob-theta" in out


def test_phases_after_the_last_step_are_reported(tmp_path: Path) -> None:
    events: list[str] = []
    train(
        tiny_config("cbf"),
        tmp_path,
        env_factory=toy_env,
        layer_factory=toy_layer,
        on_steps=lambda k: events.append("steps"),
        on_phase=events.append,
        tensorboard=False,
    )
    last = len(events) - 1 - events[::-1].index("steps")
    assert events[last + 1 :] == ["policy update", "checkpoint", "closing envs", "curve"]


def test_dry_run_table_has_minutes_per_worker_count() -> None:
    counts = estimate_worker_counts(3)
    assert counts == [1, 2, 3, 4, 8, 16]
    lines = format_estimates(
        {"smoke": [60.0 * c for c in counts], "full": [6000.0, 3000.0, 2000, 1500, 750, 375]}, counts
    )
    assert "min" in lines[0] and "1 worker" in lines[1] and "3 workers" in lines[1]
    assert lines[3].split() == ["full", "100.0", "50.0", "33.3", "25.0", "12.5", "6.2"]
    assert not any("{" in line for line in lines)


def test_dry_run_prints_the_table(tmp_path, capsys) -> None:
    dry = ["--dry-run", "--no-measure", "--json"]
    assert main(["bench", "paper", "--scale", "smoke", "--out", str(tmp_path / "b"), *dry]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out.strip().splitlines()[-1])
    assert set(summary["estimate_s_by_workers"]["full"]) == {"1", "2", "4", "8", "16"}
    full = next(line for line in out.splitlines() if line.split()[:1] == ["full"])
    assert len(full.split()) == 1 + len(estimate_worker_counts(2))
    assert "{" not in full


def test_eval_saves_its_report_in_the_run_folder_or_out(tmp_path, capsys) -> None:
    run = tmp_path / "run"
    tiny = ["--steps", "80", "--num-envs", "2", "--rollout-steps", "40", "--episode-length", "40"]
    small = ["--ppo-hidden", "16", "--ppo-minibatch-size", "40", "--residual-hidden", "16", "--no-progress"]
    assert main(["train", "--method", "cbf", "--out", str(run), *tiny, *small, "--no-tensorboard"]) == 0
    assert main(["eval", str(run), "--episodes", "2", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    saved = json.loads((run / "eval" / "eval.json").read_text())
    assert saved["return"] == pytest.approx(rep["return"]) and len(saved["per_episode"]) == 2
    with (run / "eval" / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["steps"]) for r in rows] == [40, 40]
    assert main(["eval", str(run), "--episodes", "1", "--out", str(tmp_path / "elsewhere")]) == 0
    assert json.loads((tmp_path / "elsewhere" / "eval.json").read_text())["episodes"] == 1
