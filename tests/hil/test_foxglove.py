"""Foxglove-ready run logs: well-known schemas, wall-clock log times, finite numbers, one schema per type."""

from __future__ import annotations

import json
import math
import time

import jsonschema
import pytest
from mcap.reader import make_reader

from resdob.core import Circle, HalfPlane, InvalidInputError
from resdob.hil import foxglove
from resdob.hil.foxglove import FoxgloveTopics
from resdob.hil.log import read_log
from resdob.hil.replay import check_log
from resdob.hil.session import SessionSpec, run_session

FOX_TOPICS = {"/foxglove/scene", "/foxglove/car_pose", "/tf", "/foxglove/log"}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("fox") / "run.mcap"
    before = time.time_ns()
    run_session(SessionSpec(duration_s=2.0), path)
    return path, before, time.time_ns()


def _reject_constant(token: str) -> float:
    raise AssertionError(f"non-finite JSON token {token}")


def test_log_opens_with_foxglove_schemas_on_the_wall_clock(recorded) -> None:
    path, before, after = recorded
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        names = [s.name for s in summary.schemas.values()]
        assert len(names) == len(set(names)), "a schema registered twice"
        assert {"foxglove.SceneUpdate", "foxglove.PoseInFrame", "foxglove.FrameTransform", "foxglove.Log"} <= set(names)
        assert names.count("resdob.CanFrame") == 1
        by_topic = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        assert set(by_topic) >= FOX_TOPICS
        assert all(by_topic[t].encoding == "jsonschema" for t in by_topic)
        seen: dict[str, int] = {}
        for schema, channel, message in reader.iter_messages():
            assert before <= message.log_time <= after + 10**9 * 5, "log time not on the wall clock"
            if channel.topic in FOX_TOPICS:
                obj = json.loads(message.data, parse_constant=_reject_constant)
                jsonschema.validate(obj, json.loads(schema.data))
                seen[channel.topic] = seen.get(channel.topic, 0) + 1
    assert seen["/tf"] == seen["/foxglove/car_pose"] == 200
    assert seen["/foxglove/scene"] >= 2 and seen["/foxglove/log"] >= 1  # arena + first goal; shutdown event
    log = read_log(path)
    start = log.meta("start_wall_ns")
    assert before <= start <= after and log.meta("log_time_offset_ns") == start  # lock step: clock zero = start
    assert min(m.log_time_ns for m in log.iter_all()) == start
    assert log.messages("/hil/state")[0].data["t_ns"] == 0  # payloads keep the harness clock
    assert log.meta("resdob_version")
    assert {"__class__": "Circle", "center": [0.0, 0.0], "radius": 0.8} in log.meta("specs")


def test_foxglove_log_still_replays_and_checks(recorded) -> None:
    report = check_log(recorded[0])
    assert report.ok, report.failures
    assert report.steps == 200


def _topics() -> FoxgloveTopics:
    specs = (HalfPlane(normal=(1.0, 0.0), offset=-2.0), Circle(center=(0.5, 0.0), radius=0.3))
    return FoxgloveTopics(specs, [(1.0, 1.0)], goal_radius=0.3, robot_radius=0.2, wall_half_length=2.0)


def test_scene_draws_walls_hazards_goals_and_car() -> None:
    scene = _topics().scene(1_500_000_000, goal=(1.0, 1.0))
    ents = {e["id"]: e for e in scene["entities"]}
    assert set(ents) == {"walls", "hazards", "goals", "car"}
    assert ents["walls"]["lines"][0]["points"] == [{"x": -2.0, "y": -2.0, "z": 0.0}, {"x": -2.0, "y": 2.0, "z": 0.0}]
    hz = ents["hazards"]["cylinders"][0]
    assert hz["pose"]["position"]["x"] == 0.5 and hz["size"]["x"] == pytest.approx(0.6)
    assert ents["goals"]["cylinders"][0]["color"]["a"] == 0.9  # the current goal is highlighted
    assert ents["car"]["frame_id"] == foxglove.CAR_FRAME and ents["car"]["frame_locked"]
    assert ents["car"]["timestamp"] == {"sec": 1, "nsec": 500_000_000}
    jsonschema.validate(scene, foxglove.SCHEMAS[foxglove.SCENE_TOPIC][1])


def test_events_become_log_messages_and_non_finite_states_are_left_out() -> None:
    fx = _topics()
    out = dict(fx.derive("/hil/events", 10, {"step": 3, "kind": "estop:stale_telemetry", "detail": "POSE 60 ms"}))
    assert out[foxglove.SCENE_TOPIC]["entities"]  # the first record brings the arena
    log = out[foxglove.LOG_TOPIC]
    assert log["level"] == foxglove.LOG_LEVELS["error"] and "estop:stale_telemetry" in log["message"]
    info = dict(fx.derive("/hil/events", 20, {"step": 4, "kind": "shutdown", "detail": "brake"}))
    assert info[foxglove.LOG_TOPIC]["level"] == foxglove.LOG_LEVELS["info"]
    cleared = dict(fx.derive("/hil/events", 25, {"step": 5, "kind": "estop_cleared", "detail": "10 fresh periods"}))
    assert cleared[foxglove.LOG_TOPIC]["level"] == foxglove.LOG_LEVELS["info"]
    assert fx.derive("/hil/state", 30, {"x": [1.0, "nan", 0.0, 0, 0, 0]}) == []
    assert fx.derive("/hil/state", 30, {"x": [1.0, math.inf, 0.0]}) == []
    pose = dict(fx.derive("/hil/state", 40, {"x": [1.0, 2.0, math.pi / 2, 0, 0, 0]}))
    q = pose[foxglove.TF_TOPIC]["rotation"]
    assert q["z"] == pytest.approx(math.sqrt(0.5)) and q["w"] == pytest.approx(math.sqrt(0.5))
    assert pose[foxglove.POSE_TOPIC]["pose"]["position"] == {"x": 1.0, "y": 2.0, "z": 0.0}
    # the goal marker is redrawn only when the goal changes
    assert len(fx.derive("/hil/task", 50, {"goal": [1.0, 1.0]})) == 1
    assert fx.derive("/hil/task", 60, {"goal": [1.0, 1.0]}) == []


def test_bad_geometry_is_rejected() -> None:
    with pytest.raises(InvalidInputError, match="robot_radius"):
        FoxgloveTopics((), [], goal_radius=0.3, robot_radius=0.0, wall_half_length=1.0)
    with pytest.raises(InvalidInputError, match="wall_half_length"):
        FoxgloveTopics((), [], goal_radius=0.3, robot_radius=0.2, wall_half_length=math.nan)


def test_lockstep_start_follows_source_date_epoch(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1798156800")
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for path in (a, b):
        run_session(SessionSpec(duration_s=0.3), path)
    assert read_log(a).meta("start_wall_ns") == 1798156800 * 10**9
    assert min(m.log_time_ns for m in read_log(a).iter_all()) == 1798156800 * 10**9
    assert a.read_bytes() == b.read_bytes()  # lock step + a fixed start: reproducible logs
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    with pytest.raises(InvalidInputError, match="SOURCE_DATE_EPOCH"):
        run_session(SessionSpec(duration_s=0.1), tmp_path / "c.mcap")


def test_realtime_log_times_are_on_the_wall_clock(tmp_path) -> None:
    path = tmp_path / "rt.mcap"
    before = time.time_ns()
    run_session(SessionSpec(duration_s=1.0, lockstep=False), path)
    after = time.time_ns()
    log = read_log(path)
    start, offset = log.meta("start_wall_ns"), log.meta("log_time_offset_ns")
    assert before <= start <= after and offset != start  # the monotonic clock does not start at 0
    times = [m.log_time_ns for m in log.iter_all()]
    assert times and before <= min(times) and max(times) <= after
    state = log.messages("/hil/state")[0]
    assert state.log_time_ns == state.data["t_ns"] + offset
