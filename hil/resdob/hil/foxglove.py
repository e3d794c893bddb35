"""Foxglove well-known messages derived from a run log's own topics.

A run log's ``/hil/*`` topics are resdob's JSON (non-finite numbers as the
strings ``"inf"``/``"-inf"``/``"nan"``, see :mod:`resdob.core.jsonenc`), which
Foxglove shows as raw messages and plots but cannot draw. :class:`FoxgloveTopics`
adds, next to them, JSON-encoded messages of Foxglove's well-known schemas so
the 3D and Log panels work on a log as it is:

* ``/foxglove/scene`` — ``foxglove.SceneUpdate``: walls (lines), the hazard
  (cylinder), both commute goals (the current one brighter) and the car (a
  cylinder of the robot radius, locked to the ``car`` frame);
* ``/foxglove/car_pose`` — ``foxglove.PoseInFrame`` of the car in ``world``;
* ``/tf`` — ``foxglove.FrameTransform`` ``world`` → ``car``;
* ``/foxglove/log`` — ``foxglove.Log`` for watchdog events and e-stops.

These channels carry finite numbers only: a state with a non-finite entry
produces no pose or transform for that step (the ``/hil/state`` record still
has it, spelled as a string). Their ``timestamp`` is the message's log time.
The JSON Schemas below name only the fields resdob writes, with Foxglove's
field names and types; Foxglove recognises the schemas by name.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any, Final

from resdob.core import Circle, HalfPlane, InvalidInputError, MovingCircle, SafetySpec, TimeNs

WORLD_FRAME: Final = "world"
CAR_FRAME: Final = "car"
SCENE_TOPIC: Final = "/foxglove/scene"
POSE_TOPIC: Final = "/foxglove/car_pose"
TF_TOPIC: Final = "/tf"
LOG_TOPIC: Final = "/foxglove/log"

LOG_LEVELS: Final = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}

# --- JSON Schemas (subset of the well-known schemas' fields, Foxglove's names) ---------------

_NUMBER = {"type": "number"}
_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}


def _xyz(title: str, *keys: str) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": dict.fromkeys(keys, _NUMBER), "required": list(keys)}


_VECTOR3 = _xyz("foxglove.Vector3", "x", "y", "z")
_POINT3 = _xyz("foxglove.Point3", "x", "y", "z")
_QUATERNION = _xyz("foxglove.Quaternion", "x", "y", "z", "w")
_COLOR = _xyz("foxglove.Color", "r", "g", "b", "a")
_POSE = {
    "title": "foxglove.Pose",
    "type": "object",
    "properties": {"position": _VECTOR3, "orientation": _QUATERNION},
}


def _message(title: str, props: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": dict(props),
    }


def _array(item: Mapping[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": dict(item)}


_CYLINDER = _message(
    "foxglove.CylinderPrimitive",
    {"pose": _POSE, "size": _VECTOR3, "bottom_scale": _NUMBER, "top_scale": _NUMBER, "color": _COLOR},
)
_SPHERE = _message("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VECTOR3, "color": _COLOR})
_LINE = _message(
    "foxglove.LinePrimitive",
    {
        "type": {"type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
        "pose": _POSE,
        "thickness": _NUMBER,
        "scale_invariant": {"type": "boolean"},
        "points": _array(_POINT3),
        "color": _COLOR,
    },
)
_ENTITY = _message(
    "foxglove.SceneEntity",
    {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": {**_TIME, "title": "duration"},
        "frame_locked": {"type": "boolean"},
        "cylinders": _array(_CYLINDER),
        "spheres": _array(_SPHERE),
        "lines": _array(_LINE),
    },
)

SCHEMAS: Final[dict[str, tuple[str, dict[str, Any]]]] = {
    SCENE_TOPIC: (
        "foxglove.SceneUpdate",
        _message("foxglove.SceneUpdate", {"deletions": _array({"type": "object"}), "entities": _array(_ENTITY)}),
    ),
    POSE_TOPIC: (
        "foxglove.PoseInFrame",
        _message("foxglove.PoseInFrame", {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}),
    ),
    TF_TOPIC: (
        "foxglove.FrameTransform",
        _message(
            "foxglove.FrameTransform",
            {
                "timestamp": _TIME,
                "parent_frame_id": {"type": "string"},
                "child_frame_id": {"type": "string"},
                "translation": _VECTOR3,
                "rotation": _QUATERNION,
            },
        ),
    ),
    LOG_TOPIC: (
        "foxglove.Log",
        _message(
            "foxglove.Log",
            {
                "timestamp": _TIME,
                "level": {"type": "integer", "description": "1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"},
                "message": {"type": "string"},
                "name": {"type": "string"},
                "file": {"type": "string"},
                "line": {"type": "integer", "minimum": 0},
            },
        ),
    ),
}
"""Topic → (schema name, JSON Schema) of the Foxglove channels."""

# --- messages ---------------------------------------------------------------------------


def stamp(t_ns: TimeNs) -> dict[str, int]:
    """Foxglove ``time`` of a non-negative integer-nanosecond time."""
    sec, nsec = divmod(max(0, int(t_ns)), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _vec3(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _yaw(theta: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2.0), "w": math.cos(theta / 2.0)}


def _pose(x: float, y: float, z: float = 0.0, theta: float = 0.0) -> dict[str, Any]:
    return {"position": _vec3(x, y, z), "orientation": _yaw(theta)}


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def _cylinder(x: float, y: float, radius: float, height: float, color: dict[str, float]) -> dict[str, Any]:
    return {
        "pose": _pose(x, y, height / 2.0),
        "size": _vec3(2 * radius, 2 * radius, height),
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": color,
    }


def _entity(t_ns: TimeNs, eid: str, frame: str = WORLD_FRAME, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "timestamp": stamp(t_ns),
        "frame_id": frame,
        "id": eid,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": frame != WORLD_FRAME,
        "cylinders": primitives.get("cylinders", []),
        "spheres": primitives.get("spheres", []),
        "lines": primitives.get("lines", []),
    }


def _finite(values: Sequence[Any]) -> list[float] | None:
    """The values as floats, or ``None`` if any is missing or not a finite number."""
    try:
        out = [float(v) for v in values]
    except (TypeError, ValueError):
        return None
    return out if all(math.isfinite(v) for v in out) else None


def _event_level(kind: str) -> int:
    if kind in ("shutdown", "estop_cleared"):
        return LOG_LEVELS["info"]
    if kind.startswith("estop") or kind == "flood":
        return LOG_LEVELS["error"]
    return LOG_LEVELS["warning"]


class FoxgloveTopics:
    """Derives the Foxglove messages from the records a :class:`~resdob.hil.log.McapRecorder` writes.

    Args:
        specs: The arena's safety sets (walls as half-planes, the hazard as a circle).
        goals: The commute goal points ``(x, y)``.
        goal_radius: Radius drawn around each goal, m.
        robot_radius: Radius of the car's footprint, m.
        wall_half_length: Half length of each drawn wall segment, m.
    """

    def __init__(
        self,
        specs: Sequence[SafetySpec],
        goals: Sequence[tuple[float, float]],
        *,
        goal_radius: float,
        robot_radius: float,
        wall_half_length: float,
    ) -> None:
        for name, v in (("goal_radius", goal_radius), ("robot_radius", robot_radius)):
            if not (math.isfinite(v) and v > 0):
                raise InvalidInputError(f"FoxgloveTopics: {name} must be finite and > 0, got {v}")
        if not (math.isfinite(wall_half_length) and wall_half_length > 0):
            raise InvalidInputError(f"FoxgloveTopics: wall_half_length must be finite and > 0, got {wall_half_length}")
        self.specs = tuple(specs)
        self.goals = tuple((float(g[0]), float(g[1])) for g in goals)
        self.goal_radius = float(goal_radius)
        self.robot_radius = float(robot_radius)
        self.wall_half_length = float(wall_half_length)
        self._scene_sent = False
        self._goal: tuple[float, float] | None = None

    def scene(self, t_ns: TimeNs, goal: tuple[float, float] | None = None) -> dict[str, Any]:
        """A full ``foxglove.SceneUpdate``: arena, goals (``goal`` highlighted) and the car."""
        walls, obstacles = [], []
        for spec in self.specs:
            if isinstance(spec, HalfPlane):
                (nx, ny), c = spec.normal, spec.offset
                px, py, dx, dy = c * nx, c * ny, -ny * self.wall_half_length, nx * self.wall_half_length
                walls.append(
                    {
                        "type": 0,
                        "pose": _pose(0.0, 0.0),
                        "thickness": 0.05,
                        "scale_invariant": False,
                        "points": [_vec3(px - dx, py - dy), _vec3(px + dx, py + dy)],
                        "color": _rgba(0.6, 0.6, 0.6),
                    }
                )
            elif isinstance(spec, Circle | MovingCircle):
                cx, cy = spec.center
                obstacles.append(_cylinder(cx, cy, spec.radius, 0.05, _rgba(0.9, 0.2, 0.1, 0.6)))
        goal_prims = [
            _cylinder(gx, gy, self.goal_radius, 0.02, _rgba(0.1, 0.8, 0.2, 0.9 if (gx, gy) == goal else 0.3))
            for gx, gy in self.goals
        ]
        car = _cylinder(0.0, 0.0, self.robot_radius, 0.1, _rgba(0.1, 0.4, 0.9, 0.9))
        car["pose"]["position"]["z"] = 0.05
        nose = {"pose": _pose(self.robot_radius, 0.0, 0.1), "size": _vec3(0.06, 0.06, 0.06), "color": _rgba(1, 1, 1)}
        return {
            "deletions": [],
            "entities": [
                _entity(t_ns, "walls", lines=walls),
                _entity(t_ns, "hazards", cylinders=obstacles),
                _entity(t_ns, "goals", cylinders=goal_prims),
                _entity(t_ns, "car", CAR_FRAME, cylinders=[car], spheres=[nose]),
            ],
        }

    def derive(self, topic: str, t_ns: TimeNs, obj: Mapping[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        """The Foxglove messages that a record on ``topic`` at log time ``t_ns`` implies."""
        out: list[tuple[str, dict[str, Any]]] = []
        if not self._scene_sent:
            self._scene_sent = True
            out.append((SCENE_TOPIC, self.scene(t_ns)))
        if topic == "/hil/state":
            xy = _finite(list(obj.get("x", []))[:3])
            if xy is not None and len(xy) == 3:
                x, y, theta = xy
                ts = stamp(t_ns)
                out.append((POSE_TOPIC, {"timestamp": ts, "frame_id": WORLD_FRAME, "pose": _pose(x, y, 0.0, theta)}))
                out.append(
                    (
                        TF_TOPIC,
                        {
                            "timestamp": ts,
                            "parent_frame_id": WORLD_FRAME,
                            "child_frame_id": CAR_FRAME,
                            "translation": _vec3(x, y),
                            "rotation": _yaw(theta),
                        },
                    )
                )
        elif topic == "/hil/task":
            g = _finite(list(obj.get("goal", []))[:2])
            goal = (g[0], g[1]) if g is not None and len(g) == 2 else None
            if goal is not None and goal != self._goal:
                self._goal = goal
                out.append((SCENE_TOPIC, self.scene(t_ns, goal)))
        elif topic == "/hil/events":
            kind = str(obj.get("kind", ""))
            detail = str(obj.get("detail", ""))
            message = f"{kind}: {detail}" if detail else kind
            out.append(
                (
                    LOG_TOPIC,
                    {
                        "timestamp": stamp(t_ns),
                        "level": _event_level(kind),
                        "message": f"step {obj.get('step', '?')}: {message}",
                        "name": "resdob.hil.harness",
                        "file": "",
                        "line": 0,
                    },
                )
            )
        return out


def encode(obj: Mapping[str, Any]) -> bytes:
    """Strict JSON of a Foxglove message (finite numbers only, by construction)."""
    return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()
