"""Checkpoints are data: loading one never runs code, whatever the file says."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from resdob.core import ResdobError
from resdob.learning import CHECKPOINT_FORMAT, load_checkpoint, save_checkpoint


class _Payload:
    """Unpickling this runs ``os.system`` (what a tampered checkpoint would carry)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (os.system, (f"touch {self.marker}",))


def write_tampered_checkpoint(path: Path, marker: Path) -> Path:
    """A checkpoint dict in the resdob format with a ``__reduce__`` payload inside."""
    torch.save({"format": CHECKPOINT_FORMAT, "agent": {"policy": _Payload(marker)}}, path)
    return path


def test_a_checkpoint_with_a_code_payload_is_refused_and_the_payload_never_runs(tmp_path) -> None:
    marker = tmp_path / "payload-ran"
    evil = write_tampered_checkpoint(tmp_path / "evil.pt", marker)
    # the payload is real: a full unpickle would run it
    torch.load(evil, weights_only=False)
    assert marker.exists()
    marker.unlink()
    with pytest.raises(ResdobError, match=r"refused: it names code .*system"):
        load_checkpoint(evil)
    assert not marker.exists()


def test_tensors_numpy_arrays_and_plain_data_round_trip(tmp_path) -> None:
    state = {
        "format": CHECKPOINT_FORMAT,
        "w": torch.arange(6.0).reshape(2, 3),
        "mean": np.linspace(0.0, 1.0, 5),
        "count": np.array([3], dtype=np.int64),
        "mask": np.array([True, False]),
        "rng": np.random.default_rng(1).bit_generator.state,
        "nested": {"xs": [1, 2.5, "a", None], "t": (1, 2)},
    }
    save_checkpoint(state, tmp_path / "ok.pt")
    back = load_checkpoint(tmp_path / "ok.pt")
    assert torch.equal(back["w"], state["w"])
    np.testing.assert_array_equal(back["mean"], state["mean"])
    assert back["count"].dtype == np.int64 and back["mask"].dtype == np.bool_
    assert back["rng"] == state["rng"] and back["nested"] == state["nested"]


def test_other_bad_files_get_clear_errors(tmp_path) -> None:
    with pytest.raises(ResdobError, match="no such file"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ResdobError, match="unreadable"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"format": 99}, tmp_path / "other.pt")
    with pytest.raises(ResdobError, match="not a resdob training checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
