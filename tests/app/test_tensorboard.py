"""TensorBoard event files of ``train``: on by default next to metrics.csv, off on request, resume-safe."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from resdob.app.training import (
    CHECKPOINT,
    METRICS_FILE,
    TENSORBOARD_DIR,
    TENSORBOARD_SCALARS,
    load_config,
    read_metrics,
    train,
)
from tests.learning.toy_env import tiny_config, toy_env, toy_layer


def _scalars(run: Path) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(run / TENSORBOARD_DIR))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_train_writes_every_metric_per_epoch_against_steps(tmp_path: Path) -> None:
    cfg = tiny_config("res-cbf")
    train(cfg, tmp_path, env_factory=toy_env, layer_factory=toy_layer)
    rows = read_metrics(tmp_path / METRICS_FILE)
    got = _scalars(tmp_path)
    assert "perf/steps_per_s" in got
    for field, tag in TENSORBOARD_SCALARS.items():
        if field.startswith("dob_"):  # res-cbf has no observer: nan is left out, not plotted as 0
            assert tag not in got
            continue
        assert [s for s, _ in got[tag]] == [int(r["steps"]) for r in rows], tag
        assert [v for _, v in got[tag]] == pytest.approx([r[field] for r in rows], rel=1e-6), tag


def test_no_tensorboard_writes_none(tmp_path: Path) -> None:
    train(tiny_config("cbf"), tmp_path, env_factory=toy_env, layer_factory=toy_layer, tensorboard=False)
    assert (tmp_path / METRICS_FILE).exists() and not (tmp_path / TENSORBOARD_DIR).exists()


def test_resume_does_not_plot_an_epoch_twice(tmp_path: Path) -> None:
    """Epoch 3 was logged but the run resumes from epoch 2's checkpoint: epoch 3 runs again and is plotted once."""
    cfg = tiny_config("ppo-lag")
    train(cfg, tmp_path, env_factory=toy_env, layer_factory=toy_layer, stop_after_epochs=3)
    shutil.copyfile(tmp_path / "epoch_00002.pt", tmp_path / CHECKPOINT)
    train(load_config(tmp_path), tmp_path, resume=True, env_factory=toy_env, layer_factory=toy_layer)
    steps = [s for s, _ in _scalars(tmp_path)["train/lambda"]]
    assert steps == [int(r["steps"]) for r in read_metrics(tmp_path / METRICS_FILE)]
    assert len(steps) == cfg.epochs
