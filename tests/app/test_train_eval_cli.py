"""A tiny seeded ``resdob train`` / ``resdob eval`` run for every method on the real PointGoal1 env."""

from __future__ import annotations

import json

import pytest

from resdob.app.cli import main
from resdob.core import METHOD_NAMES
from tests.learning.toy_env import one_thread

TINY = [
    "--steps", "80", "--num-envs", "2", "--epoch-steps", "40", "--episode-length", "40",
    "--ppo-hidden", "16", "--ppo-minibatch-size", "40", "--ppo-update-epochs", "2",
    "--residual-hidden", "16", "--residual-batch-size", "16", "--no-progress", "--json",
]  # fmt: skip


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    one_thread()


def _last_json(capsys) -> dict:
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_tiny_train_then_eval(tmp_path, capsys, method):
    out = tmp_path / method
    assert main(["train", "--method", method, "--seed", "3", "--out", str(out), *TINY]) == 0
    summary = _last_json(capsys)
    assert summary["exit_code"] == 0 and summary["steps"] == 80 and summary["method"] == method
    for key in ("curve", "metrics", "checkpoint", "summary"):
        assert (tmp_path / method / summary[key].split("/")[-1]).exists(), key
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["__class__"] == "TrainConfig" and cfg["method"] == method and cfg["disturbance"] == "paper"
    video = ["--video", str(out / "ep.gif")] if method == "cbf" else []
    assert main(["eval", str(out), "--episodes", "1", "--json", *video]) == 0
    rep = _last_json(capsys)
    if video:
        assert (out / "ep.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert rep["episodes"] == 1 and rep["per_episode"][0]["steps"] == 40
    for key in ("return", "cost", "violations", "interventions"):
        assert key in rep
    if method == "ppo-lag":
        assert rep["interventions"] == 0


def test_seeded_cli_runs_repeat_and_resume_matches(tmp_path, capsys):
    args = ["--method", "res-dob-cbf", "--seed", "5", *TINY, "--steps", "160"]
    assert main(["train", "--out", str(tmp_path / "a"), *args]) == 0
    assert main(["train", "--out", str(tmp_path / "b"), *args[:-2], "--steps", "80"]) == 0
    assert main(["train", "--out", str(tmp_path / "b"), "--resume", "--steps", "160", "--no-progress"]) == 0
    capsys.readouterr()

    def rows(d):
        lines = (tmp_path / d / "metrics.csv").read_text().splitlines()
        return [",".join(line.split(",")[:-1]) for line in lines]  # drop wall_s

    assert rows("a") == rows("b") and len(rows("a")) == 3


def test_existing_run_needs_resume_and_resume_rejects_other_flags(tmp_path, capsys):
    out = str(tmp_path / "r")
    assert main(["train", "--out", out, "--method", "ppo-lag", *TINY]) == 0
    assert main(["train", "--out", out, "--method", "ppo-lag", *TINY]) == 2
    assert main(["train", "--out", out, "--method", "cbf", "--overwrite", *TINY]) == 0
    assert json.loads((tmp_path / "r" / "config.json").read_text())["method"] == "cbf"
    assert main(["train", "--out", out, "--resume", "--seed", "9", "--no-progress"]) == 2
    assert main(["eval", str(tmp_path / "missing"), "--episodes", "1"]) == 2
    assert main(["eval", out, "--episodes", "0"]) == 2
    ckpt = tmp_path / "r" / "last.pt"
    ckpt.write_bytes(ckpt.read_bytes()[:100])  # truncated checkpoint: a clear error, not a traceback
    assert main(["eval", out, "--episodes", "1"]) == 2
    assert main(["train", "--out", out, "--resume", "--no-progress"]) == 2
    (tmp_path / "r" / "config.json").write_text("{not json")
    assert main(["eval", out, "--episodes", "1"]) == 2
    capsys.readouterr()


def test_ctrl_c_saves_checkpoint_and_resume_continues(tmp_path):
    """A real SIGINT to ``resdob train``: exit 130, last.pt at an epoch boundary, --resume finishes the run."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import torch

    out = tmp_path / "run"
    args = [sys.executable, "-m", "resdob", "train", "--out", str(out), "--method", "res-cbf", *TINY, "--steps", "8000"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while not (out / "last.pt").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        assert (out / "last.pt").exists(), proc.stderr.read() if proc.poll() is not None else "no checkpoint"
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["interrupted"] is True
    epoch = torch.load(out / "last.pt", weights_only=False)["epoch"]
    assert epoch == summary["epochs"] >= 1
    assert len((out / "metrics.csv").read_text().splitlines()) == epoch + 1
    from resdob.app.cli import main

    assert main(["train", "--out", str(out), "--resume", "--steps", str(80 * (epoch + 1)), "--no-progress"]) == 0
    assert torch.load(out / "last.pt", weights_only=False)["epoch"] == epoch + 1


def test_train_with_the_progress_bar(tmp_path, capsys):
    """The default (interactive) path draws a tqdm bar: its dependency must be installed."""
    argv = ["train", "--out", str(tmp_path / "bar"), *[a for a in TINY if a != "--no-progress"]]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "step" in captured.err  # tqdm writes its bar (unit="step") to stderr
    assert json.loads(captured.out.strip().splitlines()[-1])["exit_code"] == 0
