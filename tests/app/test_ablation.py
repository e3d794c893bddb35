"""`resdob bench ablation`: variant configs, the table and curves from run folders, CLI errors."""

from __future__ import annotations

import csv
import json

import pytest

from resdob.app.bench.ablation import VARIANTS, AblationRun, format_table, report, variant_config
from resdob.app.cli import main
from resdob.app.training import EpochMetrics, TrainConfig
from resdob.core import InvalidInputError


def test_old_variant_is_the_loop_before_issue_15_and_new_is_the_defaults():
    old = variant_config("old", method="ppo-lag", seed=3, steps=60_000)
    assert old.rollout_steps == 1000 and old.ppo.minibatch_size == 256 and old.seed == 3
    assert (old.backend, old.num_envs, old.ppo.update_epochs) == ("drake", 4, 10)
    assert (old.ppo.float32, old.ppo.fused_update, old.ppo.scale_rewards, old.ppo.separate_advantages) == (
        False, False, False, False,
    )  # fmt: skip
    assert old.ppo.critic_init_gain == 1.0
    assert (old.ppo.lagrange.method, old.ppo.lagrange.init) == ("gradient", 0.0)
    new = variant_config("new", method="res-dob-cbf", seed=3, steps=60_000)
    assert new == TrainConfig(method="res-dob-cbf", seed=3, steps=60_000)
    assert new.ppo.lagrange.method == "pid"
    assert variant_config("new-adam", method="ppo-lag", seed=0, steps=1).ppo.lagrange.method == "adam"
    assert set(VARIANTS) >= {"old", "new", "new-adam"}
    with pytest.raises(InvalidInputError):
        variant_config("newest", method="ppo-lag", seed=0, steps=1)


def _fake_run(folder, returns, costs):
    folder.mkdir(parents=True)
    with (folder / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(EpochMetrics.columns())
        for i, (r, c) in enumerate(zip(returns, costs)):
            m = EpochMetrics(i + 1, 1000 * (i + 1), 1, r, c, 0.0, 0.0, 0, 0, 0.5, 0.0, 0.0, 0.0, 0.0, 2.0)
            w.writerow(m.row())


def test_report_takes_the_last_fifth_of_each_run_then_mean_and_std_over_seeds(tmp_path):
    for seed, last in ((0, 10.0), (1, 20.0)):
        _fake_run(AblationRun("new", "ppo-lag", seed, 0).folder(tmp_path), [0.0] * 8 + [last, last], [30.0] * 10)
    _fake_run(AblationRun("old", "ppo-lag", 0, 0).folder(tmp_path), [1.0] * 5, [50.0] * 4 + [40.0])
    res = report(tmp_path, variants=["old", "new"], methods=["ppo-lag"], seeds=[0, 1])
    new, old = res["runs"]["new/ppo-lag"], res["runs"]["old/ppo-lag"]
    assert new["return"] == pytest.approx(15.0) and new["return_std"] == pytest.approx(5.0) and new["seeds"] == 2
    assert old["seeds"] == 1 and old["cost"] == pytest.approx(40.0) and old["steps"] == 5000
    assert new["wall_s"] == pytest.approx(20.0)
    assert (tmp_path / "ablation.png").read_bytes()[:4] == b"\x89PNG"
    assert json.loads((tmp_path / "ablation.json").read_text())["runs"].keys() == {"new/ppo-lag", "old/ppo-lag"}
    rows = format_table(res)
    assert rows[0].startswith("| variant") and any(r.startswith("| new | ppo-lag | 2 |") for r in rows)


def test_cli_rejects_unknown_variant_and_method(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "ablation", "--out", str(tmp_path), "--variants", "newest"])
    assert exc.value.code == 2
    assert main(["bench", "ablation", "--out", str(tmp_path), "--method", "sac"]) == 2
    err = capsys.readouterr().err
    assert "sac" in err
