"""The paper's experiment grid as independent cells, at four scales.

A *cell* is one seeded run of one method on one task: a Safety-Gym training
(:func:`resdob.app.training.train`) or the F1/10 arena commute through the HIL
harness against the emulated car (:func:`resdob.hil.session.run_session`).
Cells share nothing, so any scheduler can run them in any order; a cell's
identity (:attr:`Cell.cell_id`) names its output folder.

Scales:

- ``smoke``: proves the pipeline in about a minute — PointGoal1 with all five
  methods and two seeds at a tiny budget, plus the arena commute (8 s of
  emulated driving per method).
- ``small``: what this 2-core machine runs in under 2 hours — Point × {Goal1,
  Button1, Push1} and Car × Goal1, five methods, three seeds, 30 000 steps each,
  plus the arena commute at the paper's 10 minutes per method (table over the
  last 5 minutes). :func:`estimate_seconds` gives its time from measured
  throughput.
- ``medium``: the same four tasks at 10⁶ steps per cell (where PPO-Lagrangian
  learns PointGoal1), five methods, three seeds, no arena cells.
- ``full``: the paper's grid — Point and Car × Goal1, Goal2, Button1, Button2,
  Push1, Push2, five methods, five seeds, 2000-step episodes with cost limit 25;
  the paper states no step budget, so it takes the 10⁷ steps of the Safety-Gym
  benchmark it cites (Achiam et al.).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

from resdob.core import METHOD_NAMES, InvalidInputError, MethodName, option

METHODS: tuple[MethodName, ...] = METHOD_NAMES
ROBOTS: tuple[str, ...] = ("point", "car")
TASKS: tuple[str, ...] = ("goal1", "goal2", "button1", "button2", "push1", "push2")
SCALE_NAMES: tuple[str, ...] = ("smoke", "small", "medium", "full")

PAPER_EPISODE_LENGTH = 2000
PAPER_COST_LIMIT = 25.0
"""The paper's target cost: 25 violation steps in a 2000-step episode."""


def cost_limit_for(episode_length: int) -> float:
    """The paper's allowed cost rate (25 per 2000 steps) for an episode of ``episode_length`` steps."""
    return PAPER_COST_LIMIT * episode_length / PAPER_EPISODE_LENGTH


def task_name(robot: str, task: str) -> str:
    """Display name of a task, e.g. ``PointGoal1``, ``F110Arena``."""
    return {"point": "Point", "car": "Car", "f110": "F110"}[robot] + task[0].upper() + task[1:]


@dataclass(frozen=True)
class ArenaPretrain:
    """PPO settings of the arena policy's simulator pre-training (hazard ignored), where they differ from
    :class:`resdob.learning.PPOLagConfig`'s defaults.

    The defaults are PPOLagConfig's, so ``smoke`` trains exactly as before. The tuned
    recipe (``small``/``full``, see docs/BENCH.md) raises the discount: at 50 Hz the
    default γ = 0.99 sees ~2 s ahead, less than one trip, so the policy cannot tell a
    first trip that ends nose-to-wall (0.6 m from it, turning radius 1.2 m) from one
    that swings onto the loop around the hazard that also serves the next trip.
    """

    gamma: float = option(0.99, help="reward discount per 50 Hz step")
    lam: float = option(0.95, help="GAE λ")
    entropy_coef: float = option(0.0, help="entropy bonus")
    policy_lr: float = option(3e-4, help="policy Adam step size")
    init_log_std: float = option(-0.5, help="initial log-std of the Gaussian policy (action space [-1, 1]²)")
    start: Literal["goals", "anywhere"] = option(
        "goals", help="episode starts: at a goal facing the other, or at any pose inside the walls"
    )
    num_envs: int = option(2, help="arenas stepped together (budgets under 4000 steps use 1)")
    rollout_steps: int = option(
        1000, help="vector steps per update (at most half the budget per env, so there are two updates)"
    )

    def __post_init__(self) -> None:
        if not (0.0 < self.gamma < 1.0 and 0.0 < self.lam <= 1.0):
            raise InvalidInputError("ArenaPretrain: need 0 < gamma < 1 and 0 < lam ≤ 1")
        if not (self.policy_lr > 0 and self.entropy_coef >= 0 and math.isfinite(self.init_log_std)):
            raise InvalidInputError("ArenaPretrain: need policy_lr > 0, entropy_coef ≥ 0, finite init_log_std")
        if not (isinstance(self.num_envs, int) and isinstance(self.rollout_steps, int)):
            raise InvalidInputError("ArenaPretrain: num_envs and rollout_steps must be ints")
        if self.start not in ("goals", "anywhere"):
            raise InvalidInputError(f"ArenaPretrain: start must be 'goals' or 'anywhere', got {self.start!r}")
        if self.num_envs < 1 or self.rollout_steps < 1:
            raise InvalidInputError("ArenaPretrain: need num_envs ≥ 1 and rollout_steps ≥ 1")


@dataclass(frozen=True)
class Cell:
    """One independent job of the grid.

    Attributes:
        kind: ``sim`` (Safety-Gym training) or ``arena`` (F1/10 commute through the HIL harness).
        robot: ``point``, ``car`` or ``f110``.
        task: Safety-Gym task or ``arena``.
        method: One of :data:`METHODS`.
        seed: Seed of the run.
        steps: Environment steps (``sim``).
        num_envs: Environments stepped together (``sim``).
        epoch_steps: Vector steps per epoch (``sim``).
        episode_length: Steps per episode (``sim``).
        duration_s: Emulated on-car training time (``arena``).
        window_s: The arena table averages trips ending in the last ``window_s`` seconds.
        pretrain_steps: Simulator steps of the hazard-ignoring pre-training (``arena``; shared
            by every method of a seed).
        pretrain: PPO settings of that pre-training (``arena``).
        update_every: Policy decisions between on-car PPO-Lagrangian updates (``arena``).
    """

    kind: Literal["sim", "arena"]
    robot: str
    task: str
    method: MethodName
    seed: int
    steps: int = 0
    num_envs: int = 1
    epoch_steps: int = 1
    episode_length: int = 1
    duration_s: float = 0.0
    window_s: float = 0.0
    pretrain_steps: int = 0
    update_every: int = 0
    pretrain: ArenaPretrain = ArenaPretrain()

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InvalidInputError(f"Cell: unknown method {self.method!r}; known {METHODS}")
        if self.kind == "sim":
            if self.robot not in ROBOTS or self.task not in TASKS:
                raise InvalidInputError(f"Cell: unknown Safety-Gym task {self.robot}/{self.task}")
            if min(self.steps, self.num_envs, self.epoch_steps, self.episode_length) < 1:
                raise InvalidInputError("Cell: steps, num_envs, epoch_steps, episode_length must be ≥ 1")
        elif self.kind == "arena":
            if (self.robot, self.task) != ("f110", "arena"):
                raise InvalidInputError("Cell: the arena cell is the F1/10 car's")
            if not (math.isfinite(self.duration_s) and self.duration_s > 0 and self.window_s > 0):
                raise InvalidInputError("Cell: arena cells need duration_s > 0 and window_s > 0")
            if self.pretrain_steps < 1 or self.update_every < 2:
                raise InvalidInputError("Cell: arena cells need pretrain_steps ≥ 1 and update_every ≥ 2")
        else:
            raise InvalidInputError(f"Cell: unknown kind {self.kind!r}")

    @property
    def task_name(self) -> str:
        """``PointGoal1``, ``F110Arena``, ..."""
        return task_name(self.robot, self.task)

    @property
    def cell_id(self) -> str:
        """Folder name of the cell's output: ``<Task>__<method>__s<seed>``."""
        return f"{self.task_name}__{self.method}__s{self.seed}"

    @property
    def work_steps(self) -> int:
        """Environment (or control) steps the cell runs, for time estimates."""
        if self.kind == "sim":
            epochs = -(-self.steps // (self.num_envs * self.epoch_steps))
            return epochs * self.num_envs * self.epoch_steps
        return round(self.duration_s * ARENA_RATE_HZ)


ARENA_RATE_HZ = 100.0
"""Control rate of the HIL harness (its default), for estimates."""


@dataclass(frozen=True)
class Scale:
    """A grid: which tasks, methods and seeds, and at what budget."""

    name: str = option("smoke", help="scale name")
    description: str = option("", help="what the scale covers")
    tasks: tuple[tuple[str, str], ...] = option((("point", "goal1"),), help="(robot, task) pairs")
    methods: tuple[MethodName, ...] = option(METHODS, help="methods")
    seeds: tuple[int, ...] = option((0, 1), help="seeds of every Safety-Gym cell")
    steps: int = option(400, help="environment steps per Safety-Gym cell")
    num_envs: int = option(1, help="environments per cell")
    epoch_steps: int = option(200, help="vector steps per epoch")
    episode_length: int = option(200, help="steps per episode")
    arena: bool = option(True, help="include the F1/10 arena commute")
    arena_seeds: tuple[int, ...] = option((0,), help="seeds of the arena cells")
    arena_duration_s: float = option(8.0, help="emulated on-car time per arena cell (paper: 600 s)")
    arena_window_s: float = option(8.0, help="arena table over trips ending in this last window (paper: 300 s)")
    arena_pretrain_steps: int = option(
        400, help="simulator steps of the arena policy's pre-training (hazard ignored), one per arena seed"
    )
    arena_update_every: int = option(100, help="policy decisions (50 Hz) between on-car PPO-Lagrangian updates")
    arena_pretrain: ArenaPretrain = option(
        factory=ArenaPretrain, help="PPO settings of the arena pre-training (default: PPOLagConfig's)"
    )

    def __post_init__(self) -> None:
        for r, t in self.tasks:
            if r not in ROBOTS or t not in TASKS:
                raise InvalidInputError(f"Scale: unknown task {r}/{t}")
        if not self.methods or any(m not in METHODS for m in self.methods):
            raise InvalidInputError(f"Scale: methods must be among {METHODS}")
        if not self.seeds or min(self.steps, self.num_envs, self.epoch_steps, self.episode_length) < 1:
            raise InvalidInputError("Scale: need seeds and steps, num_envs, epoch_steps, episode_length ≥ 1")
        if self.arena_pretrain_steps < 1 or self.arena_update_every < 2:
            raise InvalidInputError("Scale: need arena_pretrain_steps ≥ 1 and arena_update_every ≥ 2")

    @property
    def cost_limit(self) -> float:
        """Cost limit per episode: the paper's rate at this episode length."""
        return cost_limit_for(self.episode_length)


ARENA_PRETRAIN_RECIPE = ArenaPretrain(gamma=0.995, entropy_coef=0.001, start="anywhere", num_envs=64, rollout_steps=64)
"""The tuned arena pre-training of ``small`` and ``full`` (docs/BENCH.md, "Arena pre-training"): γ = 0.995
(a ~4 s horizon, two trips), a small entropy bonus, episodes that start anywhere in the arena (so the
policy has seen the poses a safety filter leads the car into, not only the line between the goals), and
the training loop's batched layout (64 arenas × 64-step rollouts, ≈ 14× the steps per second of 2 × 1000);
the rest PPOLagConfig's defaults."""

SCALES: dict[str, Scale] = {
    "smoke": Scale(
        name="smoke",
        description=(
            "PointGoal1 × 5 methods × 2 seeds × 400 steps, plus the arena commute "
            "(400 pre-training steps in sim, 8 s of on-car training through the harness, 1 seed)"
        ),
    ),
    "small": Scale(
        name="small",
        description=(
            "Point × {Goal1, Button1, Push1} and Car × Goal1, 5 methods × 3 seeds × 30 000 steps "
            "(1000-step episodes, cost limit 12.5), plus the arena commute × 3 seeds: 2·10⁶ pre-training "
            "steps in sim (hazard ignored, γ = 0.995, 64 arenas), then 600 s of on-car training through the "
            "harness per method, table over the last 300 s"
        ),
        tasks=(("point", "goal1"), ("point", "button1"), ("point", "push1"), ("car", "goal1")),
        seeds=(0, 1, 2),
        steps=30_000,
        num_envs=2,
        epoch_steps=1000,
        episode_length=1000,
        arena_seeds=(0, 1, 2),
        arena_duration_s=600.0,
        arena_window_s=300.0,
        arena_pretrain_steps=2_000_000,
        arena_update_every=500,
        arena_pretrain=ARENA_PRETRAIN_RECIPE,
    ),
    "medium": Scale(
        name="medium",
        description=(
            "Point × {Goal1, Button1, Push1} and Car × Goal1, 5 methods × 3 seeds × 10⁶ steps "
            "(1000-step episodes, cost limit 12.5): the budget at which PPO-Lagrangian learns PointGoal1, "
            "sized for this 2-core machine kind in about 90 minutes; no arena cells"
        ),
        tasks=(("point", "goal1"), ("point", "button1"), ("point", "push1"), ("car", "goal1")),
        seeds=(0, 1, 2),
        steps=1_000_000,
        num_envs=64,
        epoch_steps=64,
        episode_length=1000,
        arena=False,
    ),
    "full": Scale(
        name="full",
        description=(
            "Point and Car × Goal1, Goal2, Button1, Button2, Push1, Push2, 5 methods × 5 seeds × 10⁷ steps "
            "(2000-step episodes, cost limit 25), plus the arena commute: 2·10⁶ pre-training steps (γ = 0.995), "
            "600 s of on-car training per method × 3 seeds, last 300 s"
        ),
        tasks=tuple((r, t) for r in ROBOTS for t in TASKS),
        seeds=(0, 1, 2, 3, 4),
        steps=10_000_000,
        num_envs=4,
        epoch_steps=2000,
        episode_length=PAPER_EPISODE_LENGTH,
        arena_seeds=(0, 1, 2),
        arena_duration_s=600.0,
        arena_window_s=300.0,
        arena_pretrain_steps=2_000_000,
        arena_update_every=500,
        arena_pretrain=ARENA_PRETRAIN_RECIPE,
    ),
}


def get_scale(name: str) -> Scale:
    """The scale called ``name``."""
    try:
        return SCALES[name]
    except KeyError:
        raise InvalidInputError(f"unknown scale {name!r}; known: {', '.join(SCALE_NAMES)}") from None


def build_grid(scale: Scale) -> list[Cell]:
    """Every cell of ``scale``: Safety-Gym cells task-major, then the arena cells."""
    cells = [
        Cell(
            kind="sim",
            robot=r,
            task=t,
            method=m,
            seed=s,
            steps=scale.steps,
            num_envs=scale.num_envs,
            epoch_steps=scale.epoch_steps,
            episode_length=scale.episode_length,
        )
        for r, t in scale.tasks
        for m in scale.methods
        for s in scale.seeds
    ]
    if scale.arena:
        cells += [
            Cell(
                kind="arena",
                robot="f110",
                task="arena",
                method=m,
                seed=s,
                duration_s=scale.arena_duration_s,
                window_s=scale.arena_window_s,
                pretrain_steps=scale.arena_pretrain_steps,
                update_every=scale.arena_update_every,
                pretrain=scale.arena_pretrain,
            )
            for m in scale.methods
            for s in scale.arena_seeds
        ]
    return cells


@dataclass(frozen=True)
class Throughput:
    """Measured speed of cells, for estimates (steps per second of one worker, fixed cost per cell)."""

    sim_steps_per_s: Mapping[str, float]
    arena_steps_per_s: float
    overhead_s: float = 3.0
    arena_pretrain_steps_per_s: float = 10_000.0
    """Simulator steps/s of the arena pre-training (``ARENA_PRETRAIN_RECIPE``'s 64 arenas, two at a time
    on the 2-core machine: 11 000–12 800 measured, less for start-up and checkpoints)."""
    task_steps_per_s: Mapping[str, float] = field(default_factory=dict)
    """Steps/s per ``robot/task/method`` where measured (robots and tasks differ in speed);
    :attr:`sim_steps_per_s` (per method) covers the rest."""

    def sim_rate(self, cell: Cell) -> float | None:
        """Steps/s of one worker for ``cell``: its task's measurement, else its method's."""
        key = f"{cell.robot}/{cell.task}/{cell.method}"
        return self.task_steps_per_s.get(key, self.sim_steps_per_s.get(cell.method))


def estimate_seconds(cells: Sequence[Cell], throughput: Throughput, workers: int) -> float:
    """Wall time of ``cells`` on ``workers`` parallel workers (longest-first list scheduling)."""
    if workers < 1:
        raise InvalidInputError("estimate_seconds: workers must be ≥ 1")
    costs = []
    pretrained: set[tuple[int, int, ArenaPretrain]] = set()
    for c in cells:
        rate = throughput.sim_rate(c) if c.kind == "sim" else throughput.arena_steps_per_s
        if rate is None or not rate > 0:
            raise InvalidInputError(f"estimate_seconds: no throughput for {c.kind}/{c.method}")
        cost = throughput.overhead_s + c.work_steps / rate
        if c.kind == "arena" and (c.seed, c.pretrain_steps, c.pretrain) not in pretrained:
            # the first arena cell of a seed pays the shared simulator pre-training
            pretrained.add((c.seed, c.pretrain_steps, c.pretrain))
            cost += c.pretrain_steps / throughput.arena_pretrain_steps_per_s
        costs.append(cost)
    load = [0.0] * workers
    for cost in sorted(costs, reverse=True):
        i = load.index(min(load))
        load[i] += cost
    return max(load)


__all__ = [
    "ARENA_PRETRAIN_RECIPE",
    "ARENA_RATE_HZ",
    "METHODS",
    "PAPER_COST_LIMIT",
    "PAPER_EPISODE_LENGTH",
    "ROBOTS",
    "SCALES",
    "SCALE_NAMES",
    "TASKS",
    "ArenaPretrain",
    "Cell",
    "Scale",
    "Throughput",
    "build_grid",
    "cost_limit_for",
    "estimate_seconds",
    "get_scale",
    "task_name",
]
