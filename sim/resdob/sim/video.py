"""Saving episodes as GIF or MP4 through imageio."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from resdob.core import InvalidInputError, ResdobError


def save_video(frames: Sequence[np.ndarray], path: str | Path, fps: float = 25.0) -> Path:
    """Write ``frames`` (``uint8`` ``(H, W, 3)``) to ``path``; the suffix picks GIF or MP4.

    MP4 needs an FFmpeg backend for imageio (``imageio-ffmpeg`` or ``av``).

    Raises:
        InvalidInputError: No frames, bad frame shape/dtype, unknown suffix.
        ResdobError: MP4 requested but no backend is installed.
    """
    import imageio.v3 as iio

    path = Path(path)
    if not frames:
        raise InvalidInputError("save_video: no frames")
    first = np.asarray(frames[0])
    for f in frames:
        a = np.asarray(f)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3 or a.shape != first.shape:
            raise InvalidInputError(f"save_video: frames must all be uint8 (H, W, 3) like the first, got {a.shape}")
    suffix = path.suffix.lower()
    stack = np.stack([np.asarray(f) for f in frames])
    if suffix == ".gif":
        iio.imwrite(path, stack, extension=".gif", duration=1000.0 / fps, loop=0)
    elif suffix == ".mp4":
        if importlib.util.find_spec("imageio_ffmpeg") is None and importlib.util.find_spec("av") is None:
            raise ResdobError("save_video: MP4 needs imageio-ffmpeg or av installed; save a .gif instead")
        iio.imwrite(path, stack, extension=".mp4", fps=fps)
    else:
        raise InvalidInputError(f"save_video: use a .gif or .mp4 path, got {path.name!r}")
    return path


def record_episode(
    env: Any,
    policy: Callable[[np.ndarray], np.ndarray],
    path: str | Path,
    *,
    steps: int = 500,
    seed: int | None = None,
    every: int = 2,
    fps: float = 25.0,
    size: int | None = None,
) -> Path:
    """Run ``policy`` in ``env`` (made with ``render_mode="rgb_array"``) and save every ``every``-th frame.

    ``size`` renders frames of ``size × size`` pixels instead of the env's default.
    """
    from resdob.sim.render import render_frame

    if env.render_mode != "rgb_array":
        raise InvalidInputError("record_episode: make the env with render_mode='rgb_array'")

    def frame() -> np.ndarray:
        return env.render() if size is None else render_frame(env, size)

    obs, _ = env.reset(seed=seed)
    frames = [frame()]
    for k in range(steps):
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        if k % every == 0:
            frames.append(frame())
        if terminated or truncated:
            break
    return save_video(frames, path, fps=fps)
