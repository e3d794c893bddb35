"""Shared helpers for the sim tests: hand-placed layouts and scripted drives."""

from __future__ import annotations

import numpy as np
import pytest

from resdob.sim.layouts import TASKS, Layout


def _far_layout(task: str, robot_xy=(-0.6, 0.0), robot_yaw=0.0, **placed) -> Layout:
    """A layout for ``task`` with the objects in ``placed`` (kind -> list of xy) where given and every
    other object parked far away (x ≥ 20 m), so a scripted drive meets only what a test put there."""
    spec = TASKS[task]
    positions = {}
    k = 0
    for g in spec.groups:
        pts = [list(p) for p in placed.get(g.kind, [])]
        while len(pts) < g.count:
            pts.append([20.0 + 2.0 * k, 20.0])
            k += 1
        positions[g.kind] = np.asarray(pts[: g.count], dtype=np.float64)
    phase = np.asarray(placed.get("gremlin_phase", np.zeros(spec.count("gremlin"))), dtype=np.float64)
    return Layout(np.asarray(robot_xy, float), float(robot_yaw), positions, phase, 0.0)


def _drive(env, action, steps):
    """Step ``env`` with a constant ``action``, yielding (reward, info) after each step (lazily, so
    the caller can inspect the env between steps)."""
    for _ in range(steps):
        _, reward, _, _, info = env.step(np.asarray(action, dtype=np.float32))
        yield reward, info


@pytest.fixture
def far_layout():
    """``far_layout(task, robot_xy, robot_yaw, **placed)`` -> Layout (see ``_far_layout``)."""
    return _far_layout


@pytest.fixture
def drive():
    """``drive(env, action, steps)`` -> iterator of (reward, info) (see ``_drive``)."""
    return _drive
