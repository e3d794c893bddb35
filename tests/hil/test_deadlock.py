"""The emulated car, driven straight at the hazard, gets around it under every filtered method.

A scripted driver that ignores the hazard (``CommutePolicy(clearance=0)``) heads
for the far goal from poses on either side, straight through the hazard. The
filter (the car's default options: deadlock escape on) must get it to the goal
without the car standing still for more than 1 s; the DOB methods without a
single violation step. Without the escape the same drive parks in front of the
hazard (the CBF-QP deadlock), which is what makes the test meaningful. The
truth (the emulator's plant state) is what is checked, not the harness's belief.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest

from resdob.core import ManualClock, Policy
from resdob.hil.emulator import CarEmulator, EmulatorConfig
from resdob.hil.harness import Harness, HarnessConfig, StepOutcome, run_lockstep
from resdob.hil.methods import MethodConfig, WorldConfig, build_method, build_plant
from resdob.hil.task import CommutePolicy, CommuteTask
from resdob.hil.transport import CanBusTransport
from resdob.methods import SafetyOptions

FILTERED = ("cbf", "dob-cbf", "res-cbf", "res-dob-cbf")
STILL_SPEED = 0.05
"""|v_x| below this (m/s) counts as standing still."""


@dataclass
class Drive:
    reached_s: float | None
    longest_still_s: float
    violation_steps: int


@dataclass(frozen=True)
class ConstantPolicy:
    """Asks for the same action every period: a policy stuck on one action (the arena's failure mode)."""

    u: tuple[float, float]

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.array(self.u, dtype=np.float64)


def drive_at_hazard(
    channel: str,
    method: str,
    x0: tuple[float, ...],
    target: int,
    *,
    seconds: float = 15.0,
    escape: bool = True,
    policy: Policy | None = None,
    until_trip: bool = True,
) -> Drive:
    """One drive from ``x0`` towards goal ``target`` until it is reached (or ``seconds`` pass).

    ``policy`` replaces the hazard-ignoring commute driver; with ``until_trip=False`` the drive
    runs the whole ``seconds``.
    """
    clock = ManualClock(0)
    host = CanBusTransport("virtual", channel, clock=clock)
    car = CanBusTransport("virtual", channel, clock=clock)
    task = CommuteTask(target=target)
    cfg = MethodConfig(method=method)
    if not escape:
        cfg = dataclasses.replace(cfg, safety=SafetyOptions(circulation=False))
    period = HarnessConfig().period_ns
    driver = CommutePolicy(clearance=0.0) if policy is None else policy
    parts = dataclasses.replace(build_method(cfg, period, task), policy=driver)
    harness = Harness(host, parts, clock, HarnessConfig(), task=task)
    emu = CarEmulator(car, build_plant(WorldConfig()), clock, EmulatorConfig(x0=x0))
    still = longest = 0.0
    reached: list[float] = []

    def on_step(_out: StepOutcome) -> None:
        nonlocal still, longest
        still = still + period / 1e9 if abs(emu.state[3]) < STILL_SPEED else 0.0
        longest = max(longest, still)
        if task.trips and not reached:
            reached.append(clock.now_ns() / 1e9)

    try:
        stop = (lambda: bool(task.trips)) if until_trip else None
        run_lockstep(harness, emu, clock, int(seconds * 1e9), on_step=on_step, should_stop=stop)
    finally:
        host.close()
        car.close()
    return Drive(reached[0] if reached else None, longest, task.total_violation_steps)


def _poses(offsets: tuple[float, ...], headings: tuple[float, ...]) -> list[tuple[tuple[float, ...], int]]:
    """Start poses at either goal, facing the other (plus heading offsets), at rest."""
    out = []
    for sx, target in ((-1.5, 1), (1.5, 0)):
        for dy in offsets:
            for dth in headings:
                out.append(((sx, dy, (0.0 if sx < 0 else math.pi) + dth, 0.0, 0.0, 0.0), target))
    return out


FAST_POSES = [((-1.5, 0.0, 0.0, 0.0, 0.0, 0.0), 1), ((1.5, 0.2, math.pi - 0.3, 0.0, 0.0, 0.0), 0)]
SLOW_POSES = _poses((-0.3, 0.0, 0.3), (-0.4, 0.0, 0.4))


def _check(method: str, d: Drive, where: object) -> None:
    assert d.reached_s is not None, f"{method} from {where}: never reached the goal ({d})"
    assert d.longest_still_s <= 1.0, f"{method} from {where}: stood still {d.longest_still_s:.2f} s"
    if "dob" in method:
        assert d.violation_steps == 0, f"{method} from {where}: {d.violation_steps} violation steps"


@pytest.mark.parametrize("method", FILTERED)
@pytest.mark.parametrize(("x0", "target"), FAST_POSES)
def test_head_on_drive_gets_around_the_hazard(channel: str, method: str, x0: tuple[float, ...], target: int) -> None:
    _check(method, drive_at_hazard(channel, method, x0, target), x0[:3])


@pytest.mark.slow
@pytest.mark.parametrize("method", FILTERED)
def test_head_on_drives_from_many_poses_get_around(channel: str, method: str) -> None:
    for i, (x0, target) in enumerate(SLOW_POSES):
        _check(method, drive_at_hazard(f"{channel}-{i}", method, x0, target), x0[:3])


def test_without_the_escape_the_filter_parks_the_car_in_front_of_the_hazard(channel: str) -> None:
    d = drive_at_hazard(channel, "res-dob-cbf", (-1.5, 0.0, 0.0, 0.0, 0.0, 0.0), 1, seconds=8.0, escape=False)
    assert d.reached_s is None and d.longest_still_s > 3.0, d


# -- the walls: a policy that keeps asking for one action ------------------------------------------------

WALL_POSES = [
    (1.6, 0.5, 0.0),  # nose to the east wall
    (1.6, 1.6, math.pi / 4),  # nose into the north-east corner
    (0.0, 1.45, 0.0),  # between hazard and north wall, along it
    (-1.5, 0.0, 0.0),  # at the west goal, facing the hazard
]
STUCK_ACTIONS = [(1.0, 0.0), (1.0, 0.27), (-1.0, 0.0)]
"""Full speed ahead straight and at full lock, and full reverse (F1/10 nominal controls ``[c_v, tan δ]``)."""


def _drive_constant(
    channel: str, method: str, pose: tuple[float, float, float], u: tuple[float, float], seconds: float
) -> None:
    """``seconds`` of a constant action from ``pose`` at rest: never still for over 1 s; DOB methods never violate."""
    d = drive_at_hazard(
        channel, method, (*pose, 0.0, 0.0, 0.0), 1, seconds=seconds, policy=ConstantPolicy(u), until_trip=False
    )
    where = (pose, u)
    assert d.longest_still_s <= 1.0, f"{method} from {where}: stood still {d.longest_still_s:.2f} s"
    if "dob" in method:
        assert d.violation_steps == 0, f"{method} from {where}: {d.violation_steps} violation steps"


@pytest.mark.parametrize("method", FILTERED)
def test_a_constant_action_is_never_parked_at_a_wall(channel: str, method: str) -> None:
    """The wall deadlock: nose to a wall (or reversing into a corner), the car backs out or shuffles out."""
    for i, (pose, u) in enumerate([(WALL_POSES[0], STUCK_ACTIONS[0]), (WALL_POSES[2], STUCK_ACTIONS[2])]):
        _drive_constant(f"{channel}-{i}", method, pose, u, 12.0)


@pytest.mark.slow
@pytest.mark.parametrize("method", FILTERED)
def test_constant_actions_from_many_poses_keep_the_car_moving(channel: str, method: str) -> None:
    for i, (pose, u) in enumerate((p, a) for p in WALL_POSES for a in STUCK_ACTIONS):
        _drive_constant(f"{channel}-{i}", method, pose, u, 20.0)


def test_without_the_escape_a_constant_action_parks_the_car_at_the_wall(channel: str) -> None:
    d = drive_at_hazard(
        channel,
        "res-dob-cbf",
        (*WALL_POSES[0], 0.0, 0.0, 0.0),
        1,
        seconds=8.0,
        escape=False,
        policy=ConstantPolicy(STUCK_ACTIONS[0]),
        until_trip=False,
    )
    assert d.longest_still_s > 3.0, d
