"""Training checkpoints on disk, and the policy interface a deployed policy needs.

One writer (``resdob train``) and several readers (resume, ``resdob eval``, the
car through :mod:`resdob.hil`) share this format, so it lives here, below both
the training loop and the harness.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from resdob.core import ResdobError, config_from_dict, config_to_dict
from resdob.learning.action_map import ActionMap
from resdob.learning.agent import PPOLagConfig

CHECKPOINT_FORMAT = 1
"""Version of the checkpoint dict (``state["format"]``)."""


def save_checkpoint(state: dict[str, Any], path: Path) -> None:
    """Write atomically (temp file + rename) so a crash never leaves a torn checkpoint."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def _allowed_globals() -> list[Any]:
    """What a checkpoint may name besides tensors and plain data: numpy arrays (the observation
    statistics and the residual's NumPy weights), and nothing that can run code."""
    reconstruct = np.zeros(1).__reduce__()[0]  # numpy's array reconstructor, wherever this numpy keeps it
    dtypes = [type(np.dtype(t)) for t in (np.float64, np.float32, np.int64, np.int32, np.uint64, np.bool_)]
    return [reconstruct, np.ndarray, np.dtype, *dtypes]


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    The file is unpickled with ``torch.load(weights_only=True)`` and the allow-list of
    :func:`_allowed_globals`: a checkpoint is data from disk (copied between machines, onto
    the car), so a file naming any other callable is refused before anything in it runs.

    Raises:
        ResdobError: No file, an unreadable (truncated, not torch) file, a file that names code
            outside the allow-list, or not a resdob checkpoint.
    """
    p = Path(path)
    if not p.is_file():
        raise ResdobError(f"checkpoint {p}: no such file")
    try:
        with torch.serialization.safe_globals(_allowed_globals()):
            state = torch.load(p, weights_only=True, map_location="cpu")
    except pickle.UnpicklingError as err:
        named = next((ln.strip() for ln in str(err).splitlines() if "GLOBAL" in ln or "global" in ln), None)
        if named is None:
            raise ResdobError(f"checkpoint {p} is unreadable (truncated or not a torch file): {err}") from err
        raise ResdobError(
            f"checkpoint {p} refused: it names code outside the checkpoint allow-list ({named}); "
            "only tensors, numpy arrays and plain data are loaded"
        ) from err
    except Exception as err:
        raise ResdobError(f"checkpoint {p} is unreadable (truncated or not a torch file): {err}") from err
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ResdobError(f"checkpoint {p} is not a resdob training checkpoint")
    return state


@dataclass(frozen=True)
class PolicyIO:
    """What deploying a trained agent elsewhere (the car) needs besides its weights.

    Attributes:
        env_id: The gymnasium id it was trained on.
        obs_dim: Observation size.
        act_dim: Action size.
        action_map: The policy-space ↔ control-box map it acted through.
        control_dt_s: The control period it acted at.
        episode_length: The episode its cost limit refers to.
        ppo: Its PPO-Lagrangian settings (for continued training).
    """

    env_id: str
    obs_dim: int
    act_dim: int
    action_map: ActionMap
    control_dt_s: float
    episode_length: int
    ppo: PPOLagConfig

    def to_dict(self) -> dict[str, Any]:
        """Plain data for the checkpoint's ``policy_io`` section."""
        return {
            "env_id": self.env_id,
            "obs_dim": int(self.obs_dim),
            "act_dim": int(self.act_dim),
            "action_low": [float(v) for v in self.action_map.lo],
            "action_high": [float(v) for v in self.action_map.hi],
            "control_dt_s": float(self.control_dt_s),
            "episode_length": int(self.episode_length),
            "ppo": config_to_dict(self.ppo),
        }

    @classmethod
    def from_dict(cls, d: Any) -> PolicyIO:
        """Inverse of :meth:`to_dict`.

        Raises:
            ResdobError: A missing or malformed field.
        """
        if not isinstance(d, dict):
            raise ResdobError("no policy_io section (written by an older resdob); retrain")
        try:
            return cls(
                env_id=str(d["env_id"]),
                obs_dim=int(d["obs_dim"]),
                act_dim=int(d["act_dim"]),
                action_map=ActionMap.from_arrays(d["action_low"], d["action_high"]),
                control_dt_s=float(d["control_dt_s"]),
                episode_length=int(d["episode_length"]),
                ppo=config_from_dict(PPOLagConfig, d["ppo"]),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise ResdobError(f"malformed policy_io ({err})") from err


__all__ = ["CHECKPOINT_FORMAT", "PolicyIO", "load_checkpoint", "save_checkpoint"]
