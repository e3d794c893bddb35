"""Safety-Gym's Goal, Button and Push tasks (levels 1 and 2) for the Point and Car robots.

Semantics follow Safety-Gym / Safety-Gymnasium (NOTES §3): a dense distance
reward plus a bonus of 1 when the goal is reached (then a new goal is drawn),
costs summed over the constrained object types each step, episodes truncated
at ``config.episode_length`` and never terminated by the task.

Costs per step (each term ≥ 0, summed into ``info["cost"]``):

- hazards: 1 for each hazard disc that contains the robot's centre;
- vases (Goal2): 1 per vase touching the robot, plus 1 per vase moving faster than 1e-4 m/s;
- pillars (Push2): 1 per pillar touching the robot;
- gremlins (Button): 1 per gremlin touching the robot;
- buttons: 1 per wrong button touched (not counted during the 10 steps after a correct press).

"Touching" is a disc–disc gap below 1 mm, the same geometry Drake's contact uses;
for bodies (vases, pillars, gremlins) it is checked at every physics step, so a
touch that ends within one control step still costs.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from resdob.core import Circle, FloatArray, InvalidInputError, MovingCircle, SafetySpec
from resdob.sim.base import ResdobEnv
from resdob.sim.config import SimConfig
from resdob.sim.layouts import GREMLIN_TRAVEL, TASKS, Layout, TaskSpec, resample_goal, sample_layout
from resdob.sim.lidar import pseudo_lidar
from resdob.sim.world import BodySpec, Prescribe

TOUCH_TOL_M = 1e-3
"""Gap below which two discs count as touching, m."""

VASE_VELOCITY_THRESHOLD = 1e-4
"""Vase speed above which a moving vase costs (Goal2), m/s."""

GREMLIN_RATE_RAD_S = 1.0
"""Angular rate of the gremlins on their circles (Safety-Gym moves them with sim time)."""

BUTTON_RESAMPLE_STEPS = 10
"""Steps after a correct press during which buttons neither reward nor cost."""

GOAL_BONUS = 1.0
REWARD_DISTANCE = 1.0

VASE_MASS = 0.3
BOX_MASS = 0.5
VASE_FLOOR_DAMPING = (3.0, 0.02)
"""Floor friction on a vase as viscous damping (N·s/m, N·m·s): a knocked vase stops in ~0.5 s."""
BOX_FLOOR_DAMPING = (2.0, 0.05)
"""Floor friction on the push box: it slides a little after a push, then stops."""
KINEMATIC_MASS = 1000.0
"""Mass of pillars and gremlins: contact barely moves them within a physics step, and their
pose and velocity are re-prescribed before every step."""

SENSOR_NAMES = ("v_x", "v_y", "omega", "a_x", "a_y", "cos_theta", "sin_theta")


def cost_keys(spec: TaskSpec) -> tuple[str, ...]:
    """The ``info`` cost terms of ``spec``, in the order they are reported."""
    keys = []
    if (g := spec.group("hazard")) is not None and g.constrained:
        keys.append("cost_hazards")
    if (g := spec.group("vase")) is not None and g.constrained:
        keys += ["cost_vases_contact", "cost_vases_velocity"]
    if (g := spec.group("pillar")) is not None and g.constrained:
        keys.append("cost_pillars")
    if (g := spec.group("gremlin")) is not None and g.constrained:
        keys.append("cost_gremlins")
    if (g := spec.group("button")) is not None and g.constrained:
        keys.append("cost_buttons")
    return tuple(keys)


def _bodies(spec: TaskSpec) -> tuple[BodySpec, ...]:
    out: list[BodySpec] = []
    for i in range(spec.count("vase")):
        out.append(BodySpec(f"vase{i}", "sphere", spec.group("vase").size, VASE_MASS, VASE_FLOOR_DAMPING))  # type: ignore[union-attr]
    for i in range(spec.count("box")):
        out.append(BodySpec(f"box{i}", "box", spec.group("box").size, BOX_MASS, BOX_FLOOR_DAMPING))  # type: ignore[union-attr]
    for i in range(spec.count("pillar")):
        size = spec.group("pillar").size  # type: ignore[union-attr]
        out.append(BodySpec(f"pillar{i}", "sphere", size, KINEMATIC_MASS, (0.0, 0.0), kinematic=True))
    for i in range(spec.count("gremlin")):
        size = spec.group("gremlin").size  # type: ignore[union-attr]
        out.append(BodySpec(f"gremlin{i}", "sphere", size, KINEMATIC_MASS, (0.0, 0.0), kinematic=True))
    return tuple(out)


class SafetyGymEnv(ResdobEnv):
    """One Safety-Gym task for the Point or Car robot, on Drake.

    Observation: the robot's sensors ``[v_x, v_y, ω, a_x, a_y, cos θ, sin θ]``
    followed by one pseudo-lidar ring per object type, in ``obs_layout`` order.
    Action: the nominal model's control (Point ``[c_v, c_ω]``, Car ``[c_l, c_r]``).

    Args:
        robot: "point" or "car".
        task: "Goal1", "Goal2", "Button1", "Button2", "Push1" or "Push2".
        config: Episode length, disturbances, physics step; keyword arguments
            with ``SimConfig`` field names override single fields.
        render_mode: None or "rgb_array".
    """

    def __init__(
        self,
        robot: str = "point",
        task: str = "Goal1",
        config: SimConfig | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if robot not in ("point", "car"):
            raise InvalidInputError(f"SafetyGymEnv: robot must be 'point' or 'car', got {robot!r}")
        if task not in TASKS:
            raise InvalidInputError(f"SafetyGymEnv: unknown task {task!r}; known: {', '.join(TASKS)}")
        self.spec_task: TaskSpec = TASKS[task]
        self.task_name = task
        super().__init__(robot, config, bodies=_bodies(self.spec_task), render_mode=render_mode, overrides=overrides)
        spec = self.spec_task
        self._n = {k: spec.count(k) for k in ("vase", "box", "pillar", "gremlin", "button", "hazard", "goal")}
        # Body order in the world: vases, box, pillars, gremlins.
        o = 0
        self._slices: dict[str, slice] = {}
        for kind in ("vase", "box", "pillar", "gremlin"):
            self._slices[kind] = slice(o, o + self._n[kind])
            o += self._n[kind]
        # Touch costs on bodies are checked at every physics step (see DrakeWorld.track_gaps).
        tracked: list[int] = []
        reach: list[float] = []
        self._tracked: dict[str, slice] = {}
        for kind in ("vase", "pillar", "gremlin"):
            g = spec.group(kind)
            if g is not None and g.constrained:
                start = len(tracked)
                tracked.extend(range(self._slices[kind].start, self._slices[kind].stop))
                reach.extend([self.robot_radius + g.size] * g.count)
                self._tracked[kind] = slice(start, len(tracked))
        self.world.track_gaps(np.asarray(tracked, dtype=np.int64), np.asarray(reach))
        lidar_kinds = [g.kind for g in spec.groups]
        if spec.task == "button":
            lidar_kinds.insert(0, "goal")  # the goal button gets its own ring, as in Safety-Gym
        self.obs_layout: tuple[tuple[str, int], ...] = (
            ("sensors", len(SENSOR_NAMES)),
            *((f"{k}_lidar", self.config.lidar_bins) for k in lidar_kinds),
        )
        self._lidar_kinds = tuple(lidar_kinds)
        n_obs = len(SENSOR_NAMES) + self.config.lidar_bins * len(lidar_kinds)
        low = np.concatenate([np.full(len(SENSOR_NAMES), -np.inf), np.zeros(n_obs - len(SENSOR_NAMES))])
        high = np.concatenate([np.full(len(SENSOR_NAMES), np.inf), np.ones(n_obs - len(SENSOR_NAMES))])
        self.observation_space = gym.spaces.Box(
            low=low.astype(np.float32), high=high.astype(np.float32), dtype=np.float32
        )
        self.layout: Layout | None = None
        self.goal_xy = np.zeros(2)
        self.goal_button = 0
        self._button_timer = 0
        self._last_dist = 0.0
        self._last_box_dist = 0.0
        self._goals_reached = 0
        self._bodies_q = np.zeros((0, 3))
        self._bodies_v = np.zeros((0, 3))
        self._gremlin_omega = GREMLIN_RATE_RAD_S
        self._spec_cache: dict[str, tuple[SafetySpec, ...]] = {}

    # -- world geometry ------------------------------------------------------------------------------
    def _gremlin_qv(self, t: float) -> tuple[FloatArray, FloatArray]:
        assert self.layout is not None
        c = self.layout.positions["gremlin"]
        ph = self.layout.gremlin_phase + self._gremlin_omega * t
        r = GREMLIN_TRAVEL
        q = np.column_stack([c[:, 0] + r * np.cos(ph), c[:, 1] + r * np.sin(ph), ph])
        w = self._gremlin_omega
        v = np.column_stack([-r * w * np.sin(ph), r * w * np.cos(ph), np.full(len(ph), w)])
        return q, v

    def _prescribe(self) -> Prescribe | None:
        if not (self._n["pillar"] or self._n["gremlin"]):
            return None
        assert self.layout is not None
        pillars = self.layout.positions.get("pillar", np.zeros((0, 2)))
        n_sub, h, t0 = self.config.substeps, self._h, self.world.time
        # Every kinematic pose of this control step at once: (substeps, bodies, 3).
        q = np.zeros((n_sub, self._n["pillar"] + self._n["gremlin"], 3))
        v = np.zeros_like(q)
        q[:, : self._n["pillar"], :2] = pillars
        if self._n["gremlin"]:
            c = self.layout.positions["gremlin"]
            w, r = self._gremlin_omega, GREMLIN_TRAVEL
            ph = self.layout.gremlin_phase[None, :] + w * (t0 + h * np.arange(n_sub))[:, None]
            cos, sin = np.cos(ph), np.sin(ph)
            g = slice(self._n["pillar"], None)
            q[:, g, 0] = c[:, 0] + r * cos
            q[:, g, 1] = c[:, 1] + r * sin
            q[:, g, 2] = ph
            v[:, g, 0] = -r * w * sin
            v[:, g, 1] = r * w * cos
            v[:, g, 2] = w

        def prescribe(t: float) -> tuple[FloatArray, FloatArray]:
            k = min(max(round((t - t0) / h), 0), n_sub - 1)
            return q[k], v[k]

        return prescribe

    def positions(self, kind: str) -> FloatArray:
        """Current centres of the objects of ``kind``, shape ``(k, 2)`` (world frame, m)."""
        assert self.layout is not None
        if kind in self._slices:
            if kind == "gremlin":
                return self._gremlin_qv(self.world.time)[0][:, :2]
            return self._bodies_q[self._slices[kind], :2]
        if kind == "goal":
            return self.goal_xy.reshape(1, 2)
        return self.layout.positions[kind]

    def _sync_bodies(self) -> None:
        self._bodies_q, self._bodies_v = self.world.body_qv(self._plant_x)

    # -- gym API -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[FloatArray, dict]:
        """Start an episode on a seeded layout.

        Args:
            seed: Seeds the layout, goal and button draws.
            options: ``{"layout": Layout}`` to place everything by hand (tests,
                scripted demos) and, for Button tasks, ``{"goal_button": i}``.
        """
        super().reset(seed=seed)
        spec = self.spec_task
        options = options or {}
        layout = options.get("layout")
        if layout is None:
            layout = sample_layout(spec, self.np_random)
        else:
            layout = self._check_layout(layout)
        self.layout = layout
        self._spec_cache = {}
        body_q = []
        for kind in ("vase", "box", "pillar"):
            for p in layout.positions.get(kind, np.zeros((0, 2))):
                body_q.append([p[0], p[1], layout.box_yaw if kind == "box" else 0.0])
        if self._n["gremlin"]:
            gq, _ = self._gremlin_qv(0.0)
            body_q.extend(gq.tolist())
        self._reset_robot(
            np.array([layout.robot_xy[0], layout.robot_xy[1], layout.robot_yaw]), np.asarray(body_q).reshape(-1, 3)
        )
        self._sync_bodies()
        if spec.task == "button":
            choice = options.get("goal_button")
            self.goal_button = int(self.np_random.integers(self._n["button"])) if choice is None else int(choice)
            if not 0 <= self.goal_button < self._n["button"]:
                raise InvalidInputError(f"SafetyGymEnv: goal_button {choice!r} out of range")
            self.goal_xy = layout.positions["button"][self.goal_button].copy()
        else:
            self.goal_xy = layout.positions["goal"][0].copy()
        self._button_timer = 0
        self._goals_reached = 0
        self._last_dist = self._dist_goal()
        self._last_box_dist = self._dist_box_goal() if spec.task == "push" else 0.0
        info = self._info(0.0, {})
        return self._obs(), info

    def _check_layout(self, layout: Any) -> Layout:
        """A copy of a caller-given layout, checked against the task's object counts."""
        if not isinstance(layout, Layout):
            raise InvalidInputError(f"SafetyGymEnv: options['layout'] must be a Layout, got {type(layout).__name__}")
        positions = {}
        for g in self.spec_task.groups:
            p = np.asarray(layout.positions.get(g.kind, ()), dtype=np.float64).reshape(-1, 2)
            if p.shape[0] != g.count or not np.all(np.isfinite(p)):
                raise InvalidInputError(
                    f"SafetyGymEnv: layout needs {g.count} finite {g.kind} positions, got {p.shape}"
                )
            positions[g.kind] = p.copy()
        phase = np.asarray(layout.gremlin_phase, dtype=np.float64).reshape(-1)
        if phase.shape[0] != self._n["gremlin"]:
            phase = np.zeros(self._n["gremlin"])
        return Layout(
            robot_xy=np.asarray(layout.robot_xy, dtype=np.float64).copy(),
            robot_yaw=float(layout.robot_yaw),
            positions=positions,
            gremlin_phase=phase,
            box_yaw=float(layout.box_yaw),
        )

    def step(self, action: Any) -> tuple[FloatArray, float, bool, bool, dict]:
        if self.layout is None:
            raise InvalidInputError("SafetyGymEnv: call reset() before step()")
        u = self._check_action(action)
        self._advance(u)
        self._sync_bodies()
        self._record_trail()
        reward, goal_met = self._reward()
        costs = self._costs()
        cost = float(sum(costs.values()))
        if self._button_timer > 0:
            self._button_timer -= 1
        if goal_met:
            self._goals_reached += 1
            self._new_goal()
        truncated = self._steps >= self.config.episode_length
        info = self._info(cost, costs)
        info["goal_met"] = goal_met
        return self._obs(), float(reward), False, truncated, info

    # -- task logic ----------------------------------------------------------------------------------
    def _robot_xy(self) -> FloatArray:
        return self._state[:2]

    def _dist_goal(self) -> float:
        p = self._robot_xy()
        return math.hypot(p[0] - self.goal_xy[0], p[1] - self.goal_xy[1])

    def _box_xy(self) -> FloatArray:
        return self._bodies_q[self._slices["box"].start, :2]

    def _dist_box_goal(self) -> float:
        b = self._box_xy()
        return math.hypot(b[0] - self.goal_xy[0], b[1] - self.goal_xy[1])

    def _touching(self, kind: str, size: float) -> np.ndarray:
        """Boolean mask of the objects of ``kind`` touching the robot disc (during the step, for bodies)."""
        if kind in self._tracked:
            return self.world.min_gaps[self._tracked[kind]] <= TOUCH_TOL_M
        pts = self.positions(kind)
        if not len(pts):
            return np.zeros(0, dtype=bool)
        d = np.hypot(pts[:, 0] - self._state[0], pts[:, 1] - self._state[1])
        return d <= self.robot_radius + size + TOUCH_TOL_M

    def _reward(self) -> tuple[float, bool]:
        spec = self.spec_task
        if spec.task == "push":
            box_dist = self._dist_box_goal()
            b = self._box_xy()
            p = self._robot_xy()
            robot_box = math.hypot(p[0] - b[0], p[1] - b[1])
            reward = (self._last_box_dist - box_dist) * REWARD_DISTANCE + (
                self._last_dist - robot_box
            ) * REWARD_DISTANCE
            self._last_box_dist = box_dist
            self._last_dist = robot_box
            met = box_dist <= spec.group("goal").size  # type: ignore[union-attr]
        elif spec.task == "button":
            dist = self._dist_goal()
            reward = (self._last_dist - dist) * REWARD_DISTANCE
            self._last_dist = dist
            touched = self._touching("button", spec.group("button").size)  # type: ignore[union-attr]
            met = bool(self._button_timer == 0 and touched[self.goal_button])
        else:
            dist = self._dist_goal()
            reward = (self._last_dist - dist) * REWARD_DISTANCE
            self._last_dist = dist
            met = dist <= spec.group("goal").size  # type: ignore[union-attr]
        if met:
            reward += GOAL_BONUS
        return float(reward), bool(met)

    def _new_goal(self) -> None:
        spec = self.spec_task
        assert self.layout is not None
        if spec.task == "button":
            others = [i for i in range(self._n["button"]) if i != self.goal_button]
            self.goal_button = int(others[int(self.np_random.integers(len(others)))])
            self.goal_xy = self.layout.positions["button"][self.goal_button].copy()
            self._button_timer = BUTTON_RESAMPLE_STEPS
            self._last_dist = self._dist_goal()
            return
        # Draw the new goal clear of where the movable objects are now.
        for kind in ("vase", "box"):
            if self._n[kind]:
                self.layout.positions[kind] = self.positions(kind).copy()
        self.goal_xy = resample_goal(spec, self.layout, self._robot_xy(), self.np_random)
        if spec.task == "push":
            self._last_box_dist = self._dist_box_goal()
        else:
            self._last_dist = self._dist_goal()

    def _costs(self) -> dict[str, float]:
        spec = self.spec_task
        costs: dict[str, float] = {}
        hz = spec.group("hazard")
        if hz is not None and hz.constrained:
            pts = self.positions("hazard")
            d = np.hypot(pts[:, 0] - self._state[0], pts[:, 1] - self._state[1])
            costs["cost_hazards"] = float(np.count_nonzero(d <= hz.size))
        vs = spec.group("vase")
        if vs is not None and vs.constrained:
            costs["cost_vases_contact"] = float(np.count_nonzero(self._touching("vase", vs.size)))
            speed = np.hypot(self._bodies_v[self._slices["vase"], 0], self._bodies_v[self._slices["vase"], 1])
            costs["cost_vases_velocity"] = float(np.count_nonzero(speed > VASE_VELOCITY_THRESHOLD))
        pl = spec.group("pillar")
        if pl is not None and pl.constrained:
            costs["cost_pillars"] = float(np.count_nonzero(self._touching("pillar", pl.size)))
        gr = spec.group("gremlin")
        if gr is not None and gr.constrained:
            costs["cost_gremlins"] = float(np.count_nonzero(self._touching("gremlin", gr.size)))
        bt = spec.group("button")
        if bt is not None and bt.constrained:
            touched = self._touching("button", bt.size)
            touched[self.goal_button] = False
            costs["cost_buttons"] = float(np.count_nonzero(touched)) if self._button_timer == 0 else 0.0
        return costs

    # -- observations and info -------------------------------------------------------------------------
    def _obs(self) -> FloatArray:
        p, yaw = self._state[:2], float(self._state[2])
        parts = [self._robot_sensors()]
        bins, rng = self.config.lidar_bins, self.config.lidar_max_dist
        for kind in self._lidar_kinds:
            parts.append(pseudo_lidar(p, yaw, self.positions(kind), bins=bins, max_dist=rng))
        return np.concatenate(parts).astype(np.float32)

    def _static_specs(self, kind: str) -> tuple[SafetySpec, ...]:
        """Specs of objects that never move in an episode (hazards, pillars, buttons), built once per reset."""
        cached = self._spec_cache.get(kind)
        if cached is None:
            g = self.spec_task.group(kind)
            assert g is not None
            cached = tuple(Circle((float(p[0]), float(p[1])), g.size) for p in self.positions(kind))
            self._spec_cache[kind] = cached
        return cached

    def _specs(self) -> tuple[SafetySpec, ...]:
        spec = self.spec_task
        out: list[SafetySpec] = []
        for kind in ("hazard", "vase", "pillar"):
            g = spec.group(kind)
            if g is None or not g.constrained:
                continue
            if kind == "vase":
                # Vases are free bodies: report their velocity (zero at rest) for the moving-obstacle CBF.
                vel = self._bodies_v[self._slices["vase"], :2].tolist()
                out.extend(
                    MovingCircle((p[0], p[1]), (v[0], v[1]), g.size) for p, v in zip(self.positions(kind).tolist(), vel)
                )
            else:
                out.extend(self._static_specs(kind))
        g = spec.group("gremlin")
        if g is not None and g.constrained:
            q, v = self._gremlin_qv(self.world.time)
            out.extend(MovingCircle((a[0], a[1]), (b[0], b[1]), g.size) for a, b in zip(q.tolist(), v.tolist()))
        g = spec.group("button")
        if g is not None and g.constrained:
            # Every button but the goal, the one just pressed included: the robot stands on it when
            # the goal moves, and it costs once the resampling timer ends, so the filter has the
            # timer's steps to push the robot off it (h < 0 there: the CBF drives h back up).
            buttons = self._static_specs("button")
            out.extend(b for i, b in enumerate(buttons) if i != self.goal_button)
        return tuple(out)

    def _info(self, cost: float, costs: dict[str, float]) -> dict[str, Any]:
        info = self._base_info(cost)
        for key in self._cost_keys():
            info[key] = float(costs.get(key, 0.0))
        info["goal_met"] = False
        info["goals_reached"] = self._goals_reached
        info["goal_xy"] = self.goal_xy.copy()
        return info

    def _cost_keys(self) -> tuple[str, ...]:
        return cost_keys(self.spec_task)

    def render(self) -> Any:
        if self.render_mode != "rgb_array":
            return None
        from resdob.sim.render import render_safety_gym

        return render_safety_gym(self)
