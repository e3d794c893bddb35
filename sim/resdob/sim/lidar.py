"""Safety-Gym's pseudo-lidar: one ring of bins per object type.

Each object lights the bin its bearing (in the robot frame) falls in with
``(max_dist − dist)/max_dist`` (closer is brighter, 0 beyond range); a bin keeps
the brightest object. With aliasing, both neighbouring bins also get the value,
weighted by where in its bin the bearing falls (Safety-Gym's ``lidar_alias``).
"""

from __future__ import annotations

import math

import numpy as np

from resdob.core import FloatArray


def pseudo_lidar(
    p_WR: FloatArray,
    yaw: float,
    p_WO: FloatArray,
    *,
    bins: int = 16,
    max_dist: float = 3.0,
    alias: bool = True,
) -> FloatArray:
    """Pseudo-lidar reading of the objects at ``p_WO`` (shape ``(k, 2)``) from the robot at ``p_WR``.

    Returns:
        Shape ``(bins,)`` with values in ``[0, 1]``; bin ``i`` covers bearings
        ``[2πi/bins, 2π(i+1)/bins)`` counter-clockwise from the robot's heading.
    """
    objs = np.asarray(p_WO, dtype=np.float64).reshape(-1, 2)
    out = [0.0] * bins
    # A plain loop: Safety-Gym rings see at most a dozen objects, where this beats numpy's ufunc.at.
    px, py = float(p_WR[0]), float(p_WR[1])
    scale = bins / (2.0 * math.pi)
    two_pi = 2.0 * math.pi
    for ox, oy in objs.tolist():
        dx, dy = ox - px, oy - py
        dist = math.hypot(dx, dy)
        sensor = (max_dist - dist) / max_dist
        if sensor <= 0.0:
            continue
        pos = ((math.atan2(dy, dx) - yaw) % two_pi) * scale
        idx = min(int(pos), bins - 1)
        if sensor > out[idx]:
            out[idx] = sensor
        if alias:
            frac = min(max(pos - idx, 0.0), 1.0)
            up, down = (idx + 1) % bins, (idx - 1) % bins
            if sensor * frac > out[up]:
                out[up] = sensor * frac
            if sensor * (1.0 - frac) > out[down]:
                out[down] = sensor * (1.0 - frac)
    return np.asarray(out, dtype=np.float64)
