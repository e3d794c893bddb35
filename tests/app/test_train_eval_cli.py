"""A tiny seeded ``resdob train`` / ``resdob eval`` run for every method on the real PointGoal1 env."""

from __future__ import annotations

import json

import pytest

from resdob.app.cli import main
from resdob.core import METHOD_NAMES
from tests.learning.toy_env import one_thread

TINY = [
    "--steps", "80", "--num-envs", "2", "--rollout-steps", "40", "--episode-length", "40",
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


def test_seeded_cli_runs_repeat_and_resume_is_deterministic(tmp_path, capsys):
    """Two resumes of one checkpoint agree; the epoch before the resume is the uninterrupted run's."""
    args = ["--method", "res-dob-cbf", "--seed", "5", *TINY, "--steps", "160"]
    assert main(["train", "--out", str(tmp_path / "a"), *args]) == 0
    for d in ("b", "c"):
        assert main(["train", "--out", str(tmp_path / d), *args[:-2], "--steps", "80"]) == 0
        assert main(["train", "--out", str(tmp_path / d), "--resume", "--steps", "160", "--no-progress"]) == 0
    capsys.readouterr()

    def rows(d):
        lines = [line.split(",") for line in (tmp_path / d / "metrics.csv").read_text().splitlines()]
        wall = lines[0].index("wall_s")
        return [",".join(c for i, c in enumerate(line) if i != wall) for line in lines]  # drop wall_s

    assert rows("b") == rows("c") and len(rows("b")) == len(rows("a")) == 3
    assert rows("b")[:2] == rows("a")[:2]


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


@pytest.mark.parametrize("where", ["file", "under-file", "/proc/resdob-run"])
def test_train_out_must_name_a_directory(tmp_path, capsys, where):
    (tmp_path / "f").write_text("x")
    out = {"file": tmp_path / "f", "under-file": tmp_path / "f" / "run"}.get(where, where)
    assert main(["train", "--out", str(out), "--method", "ppo-lag", *TINY]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and "Traceback" not in err, err
    assert (tmp_path / "f").read_text() == "x"


def test_a_tampered_checkpoint_never_runs_through_eval_or_resume(tmp_path, capsys):
    """eval, eval --checkpoint and train --resume refuse a checkpoint with a code payload before it runs."""
    from tests.learning.test_checkpoint import write_tampered_checkpoint

    out = tmp_path / "r"
    assert main(["train", "--out", str(out), "--method", "ppo-lag", *TINY]) == 0
    marker = tmp_path / "payload-ran"
    write_tampered_checkpoint(out / "last.pt", marker)
    write_tampered_checkpoint(tmp_path / "other.pt", marker)
    capsys.readouterr()
    assert main(["eval", str(out), "--episodes", "1"]) == 2
    assert main(["eval", str(out), "--episodes", "1", "--checkpoint", str(tmp_path / "other.pt")]) == 2
    assert main(["train", "--out", str(out), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("refused: it names code outside the checkpoint allow-list") == 3, err
    assert not marker.exists()


@pytest.mark.parametrize("group", [False, True], ids=["process", "process-group-with-env-workers"])
def test_ctrl_c_saves_checkpoint_and_resume_continues(tmp_path, group):
    """A real SIGINT to ``resdob train``: exit 130, last.pt at an epoch boundary, --resume finishes the run.

    The run is far longer than the test (10⁷ steps) and the signal is sent once the
    program has reported its first finished epoch on stdout, so the signal always
    lands mid-run, however fast or loaded the machine is. ``group``: the signal goes to
    the whole process group, as a terminal's Ctrl-C does, with the envs in a worker
    process (which must not die under it mid-epoch).
    """
    import os
    import signal
    import subprocess
    import sys
    import threading

    from resdob.learning import load_checkpoint

    out = tmp_path / "run"
    args = [sys.executable, "-m", "resdob", "train", "--out", str(out), "--method", "res-cbf", *TINY]
    args += ["--steps", "10000000"]
    if group:
        args += ["--backend", "drake", "--env-workers", "1"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=group)
    lines: list[str] = []
    errors: list[str] = []
    first_epoch = threading.Event()

    def reader() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("epoch"):
                first_epoch.set()
        first_epoch.set()  # EOF

    def drain() -> None:  # stderr is read too, so a full pipe can never block the run
        assert proc.stderr is not None
        errors.extend(proc.stderr)

    threads = [threading.Thread(target=f, daemon=True) for f in (reader, drain)]
    for t in threads:
        t.start()
    try:
        assert first_epoch.wait(300) and any(ln.startswith("epoch") for ln in lines), "".join(errors)
        if group:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
        proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL) if group else os.kill(proc.pid, signal.SIGKILL)
    for t in threads:
        t.join(timeout=60)
    assert proc.returncode == 130, "".join(errors)
    summary = json.loads(lines[-1])
    assert summary["interrupted"] is True
    epoch = load_checkpoint(out / "last.pt")["epoch"]
    assert epoch == summary["epochs"] >= 1
    assert len((out / "metrics.csv").read_text().splitlines()) == epoch + 1
    from resdob.app.cli import main

    assert main(["train", "--out", str(out), "--resume", "--steps", str(80 * (epoch + 1)), "--no-progress"]) == 0
    assert load_checkpoint(out / "last.pt")["epoch"] == epoch + 1


def test_first_ctrl_c_asks_for_a_stop_and_the_second_interrupts():
    import signal

    from resdob.app.training import stop_at_epoch_end

    before = signal.getsignal(signal.SIGINT)
    with stop_at_epoch_end() as asked:
        assert not asked()
        signal.raise_signal(signal.SIGINT)
        assert asked()
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is before


def test_train_with_the_progress_bar(tmp_path, capsys):
    """The default (interactive) path draws a tqdm bar: its dependency must be installed."""
    argv = ["train", "--out", str(tmp_path / "bar"), *[a for a in TINY if a != "--no-progress"]]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "step" in captured.err  # tqdm writes its bar (unit="step") to stderr
    assert json.loads(captured.out.strip().splitlines()[-1])["exit_code"] == 0
