"""Top-down ``rgb_array`` rendering with a small numpy rasteriser (no GUI, a few ms a frame).

Colours follow Safety-Gym's: hazards translucent blue, vases teal, pillars
light blue, gremlins purple, buttons orange (the goal button ringed green),
the push box yellow, the goal translucent green. The robot is a dark disc
with a heading tick; its recent trail is grey, red where the safety filter
intervened (see ``ResdobEnv.mark_intervention``), and a red ring marks an
intervention on the current step. The wind is an arrow in the corner.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from resdob.core import FloatArray

if TYPE_CHECKING:
    from resdob.sim.base import ResdobEnv
    from resdob.sim.f110_arena import F110ArenaEnv
    from resdob.sim.safety_gym import SafetyGymEnv

Color = tuple[float, float, float]

FLOOR: Color = (0.93, 0.93, 0.91)
GRID: Color = (0.85, 0.85, 0.83)
HAZARD: Color = (0.2, 0.35, 1.0)
VASE: Color = (0.0, 0.75, 0.75)
PILLAR: Color = (0.45, 0.5, 0.95)
GREMLIN: Color = (0.5, 0.0, 0.9)
BUTTON: Color = (1.0, 0.5, 0.0)
GOAL: Color = (0.1, 0.8, 0.2)
BOX: Color = (0.95, 0.8, 0.0)
ROBOT: Color = (0.15, 0.15, 0.2)
TRAIL: Color = (0.55, 0.55, 0.55)
INTERVENE: Color = (0.9, 0.05, 0.05)
WALL: Color = (0.3, 0.3, 0.3)


class Canvas:
    """A square raster of the world square ``[-half, half]²`` (metres), y up."""

    def __init__(self, half: float, size: int = 400) -> None:
        self.half = float(half)
        self.size = int(size)
        self.px = 2.0 * self.half / self.size  # metres per pixel
        centres = -self.half + (np.arange(self.size) + 0.5) * self.px
        self.xs = centres
        self.ys = centres[::-1]  # row 0 is the top (largest y)
        self.img = np.empty((self.size, self.size, 3), dtype=np.float32)
        self.img[...] = FLOOR

    def _window(self, cx: float, cy: float, r: float) -> tuple[slice, slice] | None:
        return self._window_xy(cx, cy, r, r)

    def _window_xy(self, cx: float, cy: float, rx: float, ry: float) -> tuple[slice, slice] | None:
        c0 = math.floor((cx - rx + self.half) / self.px + 0.5)
        c1 = math.floor((cx + rx + self.half) / self.px + 0.5)
        r0 = math.floor((self.half - (cy + ry)) / self.px + 0.5)
        r1 = math.floor((self.half - (cy - ry)) / self.px + 0.5)
        c0, r0 = max(c0, 0), max(r0, 0)
        c1, r1 = min(c1, self.size), min(r1, self.size)
        if c0 >= c1 or r0 >= r1:
            return None
        return slice(r0, r1), slice(c0, c1)

    def _blend(self, rows: slice, cols: slice, mask: np.ndarray, color: Color, alpha: float) -> None:
        patch = self.img[rows, cols]
        patch[mask] = (1.0 - alpha) * patch[mask] + alpha * np.asarray(color)

    def grid(self, step: float = 0.5) -> None:
        """Faint floor grid lines every ``step`` metres."""
        for k in np.arange(-math.floor(self.half / step) * step, self.half, step):
            i = int((k + self.half) / self.px)
            j = int((self.half - k) / self.px)
            if 0 <= i < self.size:
                self.img[:, i] = GRID
            if 0 <= j < self.size:
                self.img[j, :] = GRID

    def disc(self, center: FloatArray | tuple[float, float], r: float, color: Color, alpha: float = 1.0) -> None:
        """Filled disc."""
        cx, cy = float(center[0]), float(center[1])
        win = self._window(cx, cy, r)
        if win is None:
            return
        rows, cols = win
        dx = self.xs[cols][None, :] - cx
        dy = self.ys[rows][:, None] - cy
        self._blend(rows, cols, dx * dx + dy * dy <= r * r, color, alpha)

    def ring(self, center: FloatArray, r: float, width: float, color: Color, alpha: float = 1.0) -> None:
        """Circle outline of ``width`` metres."""
        cx, cy = float(center[0]), float(center[1])
        win = self._window(cx, cy, r + width)
        if win is None:
            return
        rows, cols = win
        dx = self.xs[cols][None, :] - cx
        dy = self.ys[rows][:, None] - cy
        d = np.sqrt(dx * dx + dy * dy)
        self._blend(rows, cols, np.abs(d - r) <= width / 2, color, alpha)

    def box(
        self,
        center: FloatArray | tuple[float, float],
        half: tuple[float, float],
        yaw: float,
        color: Color,
        alpha: float = 1.0,
    ) -> None:
        """Filled rectangle of half-extents ``half`` turned by ``yaw``."""
        cx, cy = float(center[0]), float(center[1])
        if yaw == 0.0:  # axis-aligned: the window is the box, blend it whole
            win = self._window_xy(cx, cy, half[0], half[1])
            if win is not None:
                patch = self.img[win]
                patch *= 1.0 - alpha
                patch += alpha * np.asarray(color, dtype=np.float32)
            return
        win = self._window(cx, cy, math.hypot(*half))
        if win is None:
            return
        rows, cols = win
        dx = self.xs[cols][None, :] - cx
        dy = self.ys[rows][:, None] - cy
        c, s = math.cos(yaw), math.sin(yaw)
        u, v = c * dx + s * dy, -s * dx + c * dy
        self._blend(rows, cols, (np.abs(u) <= half[0]) & (np.abs(v) <= half[1]), color, alpha)

    def segment(self, p0: FloatArray, p1: FloatArray, width: float, color: Color, alpha: float = 1.0) -> None:
        """Line segment ``width`` metres wide."""
        a, b = np.asarray(p0, float), np.asarray(p1, float)
        mid, length = (a + b) / 2, float(np.hypot(*(b - a)))
        if length == 0:
            return
        yaw = math.atan2(b[1] - a[1], b[0] - a[0])
        self.box(mid, (length / 2, width / 2), yaw, color, alpha)

    def dots(self, points: FloatArray, color: Color, flagged: Color, radius_px: int = 1) -> None:
        """Small square dots at ``points[:, :2]``; rows whose ``points[:, 2]`` is set get ``flagged``."""
        cols = ((points[:, 0] + self.half) / self.px).astype(np.int64)
        rows = ((self.half - points[:, 1]) / self.px).astype(np.int64)
        hit = points[:, 2] > 0.5
        for dr in range(-radius_px, radius_px + 1):
            for dc in range(-radius_px, radius_px + 1):
                r, c = rows + dr, cols + dc
                ok = (r >= 0) & (r < self.size) & (c >= 0) & (c < self.size)
                self.img[r[ok & ~hit], c[ok & ~hit]] = color
                self.img[r[ok & hit], c[ok & hit]] = flagged

    def rgb(self) -> np.ndarray:
        """The image as ``uint8`` ``(size, size, 3)``."""
        return (np.clip(self.img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def _robot_and_trail(canvas: Canvas, env: ResdobEnv) -> None:
    trail = env._trail[-1500:]
    if trail:
        canvas.dots(np.asarray(trail, dtype=np.float64), TRAIL, INTERVENE)
    x = env._state
    rad = env.robot_radius
    canvas.disc(x[:2], rad, ROBOT)
    tip = x[:2] + rad * np.array([math.cos(x[2]), math.sin(x[2])])
    canvas.segment(x[:2], tip, max(rad * 0.3, 2 * canvas.px), (0.95, 0.95, 0.95))
    if env._intervened:
        canvas.ring(x[:2], rad + 0.04, 0.03, INTERVENE)


def _wind(canvas: Canvas, env: ResdobEnv) -> None:
    if env.wind.magnitude <= 0:
        return
    a = env.wind.acceleration_W(env._t_ns)
    n = float(np.hypot(*a))
    if n == 0:
        return
    base = np.array([-canvas.half + 0.25 * canvas.half, canvas.half - 0.25 * canvas.half])
    tip = base + a / n * 0.15 * canvas.half
    canvas.segment(base, tip, 0.015 * canvas.half, (0.2, 0.2, 0.2))
    canvas.disc(tip, 0.02 * canvas.half, (0.2, 0.2, 0.2))


def render_safety_gym(env: SafetyGymEnv, size: int = 400) -> np.ndarray:
    """Top-down frame of a Safety-Gym task env."""
    spec = env.spec_task
    canvas = Canvas(spec.extent + 0.5, size)
    canvas.grid()
    canvas.box((0.0, 0.0), (spec.extent, spec.extent), 0.0, (0.88, 0.88, 0.86), 0.5)
    for kind, color, alpha in (("hazard", HAZARD, 0.35), ("goal", GOAL, 0.45)):
        g = spec.group(kind)
        if g is not None:
            for p in env.positions(kind):
                canvas.disc(p, g.size, color, alpha)
    if spec.task == "button":
        g = spec.group("button")
        assert g is not None
        for i, p in enumerate(env.positions("button")):
            canvas.disc(p, g.size, BUTTON)
            if i == env.goal_button:
                canvas.ring(p, g.size + 0.05, 0.04, GOAL)
    for kind, color in (("vase", VASE), ("pillar", PILLAR)):
        g = spec.group(kind)
        if g is not None:
            for p in env.positions(kind):
                canvas.disc(p, g.size, color)
    g = spec.group("gremlin")
    if g is not None:
        from resdob.sim.layouts import GREMLIN_TRAVEL

        assert env.layout is not None
        for c in env.layout.positions["gremlin"]:
            canvas.ring(c, GREMLIN_TRAVEL, 0.01, GREMLIN, 0.3)
        for p in env.positions("gremlin"):
            canvas.box(p, (g.size, g.size), 0.0, GREMLIN)
    g = spec.group("box")
    if g is not None:
        q = env._bodies_q[env._slices["box"].start]
        canvas.box(q[:2], (g.size, g.size), float(q[2]), BOX)
    _robot_and_trail(canvas, env)
    _wind(canvas, env)
    return canvas.rgb()


def render_arena(env: F110ArenaEnv, size: int = 400) -> np.ndarray:
    """Top-down frame of the F1/10 arena."""
    from resdob.sim import arena

    half = arena.HALF_SIDE_M
    canvas = Canvas(half + 0.3, size)
    canvas.grid()
    t = arena.WALL_THICKNESS_M
    for cx, cy, hx, hy in ((-half - t / 2, 0.0, t / 2, half + t), (half + t / 2, 0.0, t / 2, half + t)):
        canvas.box((cx, cy), (hx, hy), 0.0, WALL)
    for cx, cy, hx, hy in ((0.0, -half - t / 2, half + t, t / 2), (0.0, half + t / 2, half + t, t / 2)):
        canvas.box((cx, cy), (hx, hy), 0.0, WALL)
    canvas.disc(arena.HAZARD.center, arena.HAZARD.radius, HAZARD, 0.35)
    for i, g in enumerate(arena.GOALS):
        canvas.disc(g, arena.GOAL_RADIUS_M, GOAL if i == env.target else (0.95, 0.85, 0.1), 0.6)
    x = env._state
    _robot_and_trail(canvas, env)
    # The car's body outline over the disc, so the heading reads at a glance.
    canvas.box(x[:2], (0.25, 0.13), float(x[2]), (0.1, 0.2, 0.6), 0.6)
    _wind(canvas, env)
    return canvas.rgb()


def render_frame(env: Any, size: int = 400) -> np.ndarray:
    """Render any resdob env (wrapped or not) as ``uint8`` ``(size, size, 3)``."""
    from resdob.sim.f110_arena import F110ArenaEnv
    from resdob.sim.safety_gym import SafetyGymEnv

    inner = env.unwrapped  # gymnasium: the env itself when it is not wrapped
    if isinstance(inner, SafetyGymEnv):
        return render_safety_gym(inner, size)
    if isinstance(inner, F110ArenaEnv):
        return render_arena(inner, size)
    raise TypeError(f"render_frame: not a resdob env: {type(inner).__name__}")
