"""Deadlock escape for car-like and unicycle robots: the QP's reference turns or backs out.

A CBF-QP on a kinematic bicycle (or unicycle) deadlocks in front of a round
obstacle: driving straight at it, the barrier's gradient is parallel to the
heading, the steering input has no effect on ``ḣ`` (``∂ḣ/∂s ∝ n·e⊥ = 0``), the
only way to keep ``h ≥ 0`` is to brake, and at standstill the steering has no
authority at all (``θ̇ = k_ω·v·s``). The QP then holds the car still for as long
as the policy keeps asking to go forward (Reis et al. 2021 show that such
undesired equilibria are generic for CBF-QPs).

This module changes only the *reference* the QP projects, never its constraints:

* **collision cone** — the reference is "blocked" when the straight line along
  its direction of travel (the heading, or its opposite for a reverse
  reference, which is handled as the mirror image) enters a circle inflated by
  ``margin_m`` within ``lookahead_m`` (the collision-cone test of
  collision-cone CBFs, here used to pick the reference, not as a barrier);
* **circulation** — a blocked reference is replaced by full steering lock away
  from the circle (the side the circle's centre is not on; exactly head-on,
  ``sense``) at no less than ``min_speed``, so the car turns while it still has
  speed instead of braking straight; the QP still brakes as much as the robust
  HOCBF needs;
* **back out and re-plan** — when the car is blocked and either within
  ``reverse_band_m`` of the circle and unable to turn clear at full lock (the
  forward arc of the model's turning radius meets the inflated circle) or
  stopped (``|v| < stall_speed``) within ``stall_band_m`` (where the HOCBF holds
  it), the reference reverses with the opposite lock, which turns the heading
  away while the car backs off. It keeps reversing until the forward arc clears
  *and* the car is out of ``reverse_band_m`` — the car's own negative speed is
  the memory, so the escape needs no hidden state and cannot flip between
  forward and reverse at one spot — then drives forward along the arc;
* **walls** — a half-plane is blocked when the line of travel reaches the wall
  inflated by ``margin_m`` within ``lookahead_m`` (inside that margin: the wall
  itself); the full-lock arc clears it when the whole turning circle stays on
  the safe side of the inflated wall. The most urgent obstacle, circle or wall
  (the nearest entry), decides. Nose-first at a wall the car backs out as in
  front of a circle; in a corner, where the way out has less free room than
  ``stall_band_m``, it goes on along the reference's way at full lock instead,
  and each leg ends where the filter stops it, so it shuffles out in a
  multi-point turn;
* **tangent** — beside the circle (within ``reverse_band_m``, not blocked), a
  reference that steers towards it is straightened, so the car drives on along
  the tangent instead of being braked against the margin (a car whose turning
  radius exceeds the margin's cannot orbit it at the margin).

A robot that can turn in place (a yaw-rate input: the Point's ``[c_v, c_ω]``,
the differential-drive Car's ``[c_l, c_r]``; detected from the model's input
matrix at standstill) deadlocks differently: driving at a hazard the HOCBF
brakes it onto the line to the centre, or into the band ``h ≲ γ/α_2`` where
the robust margin ``α_1·γ`` exceeds what the drift leaves at low speed and
no input moves ``ψ₁`` in the first instant (the QP needs slack and its row's
direction flips with the sign of a tiny speed). It needs no reversing:

* **cone edge** — a blocked reference (the same collision-cone test within
  ``turn_lookahead_m``, circles inflated by ``turn_margin_m``, wide enough to
  keep the robot out of that band)
  turns towards the nearer edge of the cone at the rate ``e / turn_time_s`` and
  keeps its speed command scaled by ``cos e``, so the robot slows, turns and
  passes along the edge; the turn is mapped to the controls through the model's
  input matrix, and the turn wins over the drive when the box cannot hold both.

Why the robust-HOCBF guarantee is untouched: the paper's forward invariance
holds for *any* reference, because the QP enforces the robust constraint row
``a·u ≥ b`` whatever ``u_RL`` is; this module only moves the point the QP
projects. The constraint rows, the DOB margin ``‖∂ψ/∂x‖·γ``, the slack and the
backup action are computed exactly as without it (see docs/SAFETY.md §5.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from resdob.core import ControlAffineModel, FloatArray, InvalidInputError, option
from resdob.safety.barriers import SpecBatch

__all__ = ["CirculationConfig", "circulate"]


@dataclass(frozen=True)
class CirculationConfig:
    """Settings of the deadlock escape (:func:`circulate`): ``[speed, steer]`` models and turn-in-place ones."""

    lookahead_m: float = option(
        0.8, help="A forward reference is blocked when its line enters a circle this close (m)."
    )
    margin_m: float = option(0.1, help="Inflation of each circle for the cone and arc tests (m).")
    reverse_band_m: float = option(0.25, help="Back out only within this barrier value of the circle (m).")
    min_speed: float = option(0.5, help="Speed command kept while turning clear (m/s): steering needs speed.")
    reverse_speed: float = option(0.6, help="Speed of backing out (m/s; capped by the model's reverse bound).")
    stall_speed: float = option(0.1, help="Below this speed a blocked car counts as stalled (m/s).")
    stall_band_m: float = option(0.25, help="A stalled blocked car within this barrier value backs out (m).")
    sense: float = option(1.0, help="Turn when exactly head-on: +1 left, -1 right.")
    turn_lookahead_m: float = option(
        0.3, help="Turn-in-place robots: a reference is blocked when its line enters a circle this close (m)."
    )
    turn_margin_m: float = option(
        0.2,
        help="Turn-in-place robots: inflation of each circle for the cone test (m); it must clear the band "
        "near a circle where the robust HOCBF cannot hold a stopped robot (≈ γ/α_2)",
    )
    turn_time_s: float = option(
        0.15, help="Turn-in-place robots: time constant of the turn towards the cone's edge (s)."
    )
    walls: bool = option(
        True, help="Car-like robots: escape walls (half-planes) and corners too; off: circles only (before 22 Dec)."
    )
    speed_state: int = option(3, help="State index of the forward speed v_x.")
    speed_control: int = option(0, help="Control index of the speed command.")
    steer_control: int = option(1, help="Control index of the steering input.")

    def __post_init__(self) -> None:
        for name in (
            "lookahead_m",
            "margin_m",
            "reverse_band_m",
            "min_speed",
            "reverse_speed",
            "stall_speed",
            "stall_band_m",
            "turn_time_s",
            "turn_margin_m",
            "turn_lookahead_m",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InvalidInputError(f"CirculationConfig: {name} must be finite and ≥ 0, got {v}")
        if self.sense not in (-1.0, 1.0):
            raise InvalidInputError(f"CirculationConfig: sense must be +1 or -1, got {self.sense}")
        if self.speed_control == self.steer_control or min(self.speed_control, self.steer_control) < 0:
            raise InvalidInputError("CirculationConfig: speed_control and steer_control must be two control indices")
        if self.speed_state < 0:
            raise InvalidInputError("CirculationConfig: speed_state must be a state index")
        if self.turn_time_s <= 0:
            raise InvalidInputError("CirculationConfig: turn_time_s must be > 0")


@dataclass(frozen=True)
class _Cone:
    """The collision-cone test of ``N`` directions of travel against ``K`` circles, ``(N, K)`` each.

    ``ex``, ``ey`` are the unit directions of travel, ``(N,)``.
    """

    ex: FloatArray
    ey: FloatArray
    wx: FloatArray
    wy: FloatArray
    r_hit: FloatArray
    along: FloatArray
    cross: FloatArray
    dist: FloatArray
    entry: FloatArray
    blocked: np.ndarray

    @classmethod
    def of(
        cls,
        px: FloatArray,
        py: FloatArray,
        direction: FloatArray,
        circles: FloatArray,
        inflation: float,
        lookahead: float,
        moving: np.ndarray,
    ) -> _Cone:
        """Blocked: the line along ``direction`` enters a circle inflated by ``inflation`` within ``lookahead``."""
        ex, ey = np.cos(direction), np.sin(direction)
        wx, wy = circles[:, :, 0] - px[:, None], circles[:, :, 1] - py[:, None]
        r_hit = circles[:, :, 4] + inflation
        along = wx * ex[:, None] + wy * ey[:, None]
        cross = ex[:, None] * wy - ey[:, None] * wx  # > 0: the centre is on the left of the direction of travel
        dist = np.hypot(wx, wy)
        entry = along - np.sqrt(np.maximum(r_hit * r_hit - cross * cross, 0.0))
        blocked = (along > 0) & (np.abs(cross) < r_hit) & ((entry < lookahead) | (dist < r_hit)) & moving[:, None]
        return cls(ex, ey, wx, wy, r_hit, along, cross, dist, entry, blocked)


@dataclass(frozen=True)
class _Walls:
    """The look-ahead test of ``N`` directions of travel against ``Kp`` half-planes ``n·p ≥ offset``, ``(N, Kp)``.

    ``h`` is the barrier value ``n·p − offset − r_p``; a direction of travel closing on the
    wall (``n·e < 0``) is blocked when the line along it reaches the wall inflated by the
    margin within the look-ahead (inside that margin: when it reaches the wall's barrier
    itself within the look-ahead). ``cross`` has the sign
    convention of :class:`_Cone` (``> 0``: the wall is on the left of the direction of travel).
    """

    normal: FloatArray
    offset: FloatArray
    h: FloatArray
    entry: FloatArray
    cross: FloatArray
    blocked: np.ndarray

    @classmethod
    def of(
        cls,
        px: FloatArray,
        py: FloatArray,
        ex: FloatArray,
        ey: FloatArray,
        planes: FloatArray,
        robot_radius: float,
        margin: float,
        lookahead: float,
        moving: np.ndarray,
    ) -> _Walls:
        """The test for the wall rows ``planes (N, Kp, 5)`` of a :class:`SpecBatch`."""
        normal, offset = planes[:, :, 0:2], planes[:, :, 4]
        nx, ny = normal[:, :, 0], normal[:, :, 1]
        h = nx * px[:, None] + ny * py[:, None] - offset - robot_radius
        closing = -(nx * ex[:, None] + ny * ey[:, None])  # speed of approach per unit speed
        with np.errstate(divide="ignore", invalid="ignore"):
            entry = np.where(closing > 0, (h - margin) / closing, np.inf)
            reach = np.where(closing > 0, h / closing, np.inf)  # to the barrier itself
        cross = ex[:, None] * (-ny) - ey[:, None] * (-nx)  # e × (−n): the wall lies along −n
        # inside the margin band only a line that reaches the barrier within the look-ahead is blocked,
        # so a car running along a wall inside the band (closing at a grazing angle) drives on
        blocked = (closing > 0) & np.where(h >= margin, entry < lookahead, reach < lookahead) & moving[:, None]
        return cls(normal, offset, h, entry, cross, blocked)


def circulate(
    model: ControlAffineModel,
    cfg: CirculationConfig,
    x: FloatArray,
    u: FloatArray,
    specs: SpecBatch,
    *,
    robot_radius: float,
    position_indices: tuple[int, int],
    heading_index: int,
) -> tuple[FloatArray, np.ndarray]:
    """The QP reference for ``N`` robots: ``u`` where it is not blocked, else turn (or back out).

    Robots that can turn in place (see :func:`_turn_matrix`) take the cone-edge escape, the others the
    bicycle's turn-or-back-out one.

    Args:
        model: The filter's nominal model (its input matrix gives the turning radius).
        cfg: Escape settings.
        x: States ``(N, n)``.
        u: References ``(N, m)`` (the policy's actions).
        specs: Packed specs; only the circles (at their current centres) are used.
        robot_radius: ``r_p``, m.
        position_indices: Where ``(x, y)`` sits in the state.
        heading_index: Where ``θ`` sits in the state.

    Returns:
        ``(u_ref, engaged)``: the shaped references and which environments were changed.
    """
    n_env = x.shape[0]
    out = np.array(u, dtype=np.float64, copy=True)
    engaged = np.zeros(n_env, dtype=bool)
    kc = specs.num_circles
    circles = specs.data[:, :kc, :]
    planes = specs.data[:, kc:, :] if cfg.walls else specs.data[:, kc:kc, :]
    if kc + planes.shape[1] == 0 or n_env == 0:
        return out, engaged
    m_turn = _turn_matrix(model, cfg, x, heading_index)
    if m_turn is not None:
        if kc == 0:
            return out, engaged
        return _turn_in_place(
            model,
            cfg,
            x,
            u,
            specs,
            m_turn,
            robot_radius=robot_radius,
            position_indices=position_indices,
            heading_index=heading_index,
        )
    iv, ic, isteer = cfg.speed_state, cfg.speed_control, cfg.steer_control
    bounds = model.control_bounds
    lo, hi = bounds.lower_array, bounds.upper_array
    s_lim = min(-lo[isteer], hi[isteer])
    moving = u[:, ic] != 0
    if not (s_lim > 0 and moving.any()):
        return out, engaged
    # A reverse reference is the forward case mirrored: the direction of travel is θ + π, the
    # speed and the speed command change sign, and so does the steering that turns it left.
    back = u[:, ic] < 0
    sign = np.where(back, -1.0, 1.0)
    px, py = x[:, position_indices[0]], x[:, position_indices[1]]
    th = x[:, heading_index] + np.where(back, math.pi, 0.0)
    v = sign * x[:, iv]
    c_ref = sign * u[:, ic]
    c_max = np.where(back, -lo[ic], hi[ic])  # most speed in the direction of travel
    c_rev = np.where(back, hi[ic], -lo[ic])  # most speed against it
    cone = _Cone.of(px, py, th, circles, robot_radius + cfg.margin_m, cfg.lookahead_m, moving)
    walls = _Walls.of(px, py, cone.ex, cone.ey, planes, robot_radius, cfg.margin_m, cfg.lookahead_m, moving)
    # circles and walls side by side, (N, Kc + Kp): barrier value, entry distance, side, blocked
    h_all = np.concatenate([cone.dist - (cone.r_hit - cfg.margin_m), walls.h], axis=1)
    entry_all = np.concatenate([cone.entry, walls.entry], axis=1)
    cross_all = np.concatenate([cone.cross, walls.cross], axis=1)
    along_all = np.concatenate([cone.along, np.zeros_like(walls.h)], axis=1)  # a wall is always abeam
    blocked_k = np.concatenate([cone.blocked, walls.blocked], axis=1)
    near_k = h_all < cfg.reverse_band_m
    if not (blocked_k.any() or near_k.any()):
        return out, engaged
    # the most urgent obstacle of each env: a blocked one first (nearest entry), else the nearest
    key = np.where(blocked_k, entry_all, np.where(near_k, 1e6 + h_all, np.inf))
    k = np.argmin(key, axis=1)
    rows = np.arange(n_env)
    blocked = blocked_k[rows, k]
    c_cross, c_along, h = cross_all[rows, k], along_all[rows, k], h_all[rows, k]
    sigma = np.where(np.abs(c_cross) > 1e-9, -np.sign(c_cross), cfg.sense)  # +1: turn left
    # steering that turns the direction of travel left, from the model's yaw column at a usable speed
    x_turn = np.array(x, dtype=np.float64, copy=True)
    v_turn = np.maximum(np.abs(v), max(cfg.min_speed, 1e-3))
    x_turn[:, iv] = v_turn
    yaw_gain = np.asarray(model.g(x_turn), dtype=np.float64)[:, heading_index, isteer]
    left = np.where(yaw_gain >= 0, 1.0, -1.0) * sign
    # the arc at full lock: centre o, radius rho. Clear of a circle when it misses the inflated circle or
    # encloses it; clear of a wall when the whole turning circle stays on the safe side of the inflated
    # wall (its point nearest the wall is where the heading runs parallel to it). No yaw authority:
    # rho = inf, the arc is NaN and never clear.
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = v_turn / np.abs(yaw_gain * s_lim)
        ox, oy = px - sigma * rho * cone.ey, py + sigma * rho * cone.ex
        d_o = np.hypot(ox[:, None] - circles[:, :, 0], oy[:, None] - circles[:, :, 1])
        clear_circles = (d_o >= rho[:, None] + cone.r_hit) | (d_o + cone.r_hit <= rho[:, None])
        gap_o = walls.normal[:, :, 0] * ox[:, None] + walls.normal[:, :, 1] * oy[:, None] - walls.offset
        clear_walls = gap_o - robot_radius - cfg.margin_m >= rho[:, None]
        clear = np.isfinite(rho) & np.concatenate([clear_circles, clear_walls], axis=1)[rows, k]
    near = h < cfg.reverse_band_m
    stalled = (np.abs(v) < cfg.stall_speed) & (h < cfg.stall_band_m)
    backing = v <= -cfg.stall_speed
    # backing out continues until the arc clears and the car is out of the band (no livelock at the switch);
    # otherwise back out when the arc cannot clear close by, or when the HOCBF has stopped the car
    reverse = blocked & np.where(backing, ~clear | near, (near & ~clear) | stalled)
    # ... unless the way out is shut too (a corner): a way out with less free room than the stall band
    # (measured to the barriers themselves, not the inflated ones) is not taken; the car goes on along
    # the reference's way at full lock instead, so it shuffles out of the corner in a multi-point turn
    if cfg.walls and reverse.any():  # (with the walls, as recorded since 22 Dec)
        reverse &= _room(px, py, th + math.pi, circles, planes, robot_radius, cfg.lookahead_m) > cfg.stall_band_m
    turn = blocked & ~reverse
    # beside an obstacle (not blocked, centre abeam or ahead), a reference that turns towards it is
    # straightened: the car drives on along the tangent instead of being braked against the margin
    inward = np.sign(u[:, isteer] * left) == np.sign(c_cross)
    straighten = moving & ~blocked & near & (c_along >= 0) & inward & (u[:, isteer] != 0)
    steer_left = left * s_lim
    out[turn, isteer] = (sigma * steer_left)[turn]
    out[turn, ic] = (sign * np.maximum(c_ref, np.minimum(cfg.min_speed, c_max)))[turn]
    out[reverse, isteer] = (-sigma * steer_left)[reverse]
    out[reverse, ic] = (-sign * np.minimum(cfg.reverse_speed, np.maximum(c_rev, 0.0)))[reverse]
    out[straighten, isteer] = 0.0
    engaged = turn | reverse | straighten
    return out, engaged


def _room(
    px: FloatArray,
    py: FloatArray,
    direction: FloatArray,
    circles: FloatArray,
    planes: FloatArray,
    robot_radius: float,
    lookahead: float,
) -> FloatArray:
    """Free distance along ``direction`` to the nearest circle or wall (barrier ``h = 0``) within ``lookahead``.

    ``inf`` where nothing closes within the look-ahead; negative where the robot is already past a barrier.
    """
    every = np.ones(px.shape[0], dtype=bool)
    cone = _Cone.of(px, py, direction, circles, robot_radius, lookahead, every)
    walls = _Walls.of(px, py, cone.ex, cone.ey, planes, robot_radius, 0.0, lookahead, every)
    entry = np.concatenate(
        [np.where(cone.blocked, cone.entry, np.inf), np.where(walls.blocked, walls.entry, np.inf)], axis=1
    )
    return np.asarray(entry.min(axis=1, initial=np.inf))


def _turn_matrix(
    model: ControlAffineModel, cfg: CirculationConfig, x: FloatArray, heading_index: int
) -> FloatArray | None:
    """``M (N, 2, 2)`` mapping the two controls to ``(v̇_x, θ̇)``, when every robot can turn in place.

    A unicycle with a yaw-rate input (the Point: ``θ̇ = k_ω·c_ω``; the Car:
    ``θ̇ = k_ω·(c_r − c_l)``) has yaw authority at standstill: ``M`` evaluated at
    ``v_x = 0`` is invertible. A bicycle (``θ̇ ∝ v``) has not; it takes the
    turn-or-back-out escape.
    """
    if model.control_dim != 2:
        return None
    rows = [cfg.speed_state, heading_index]
    x0 = np.array(x, dtype=np.float64, copy=True)
    x0[:, cfg.speed_state] = 0.0
    if not _invertible(np.asarray(model.g(x0), dtype=np.float64)[:, rows, :]):
        return None
    m = np.asarray(np.asarray(model.g(x), dtype=np.float64)[:, rows, :])
    return m if _invertible(m) else None  # (a model singular at the state itself: the bicycle's escape)


def _invertible(m: FloatArray) -> bool:
    """Every ``2 × 2`` matrix of the batch is well away from singular (relative to its size)."""
    det = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]
    scale = np.abs(m).reshape(m.shape[0], -1).max(axis=1)
    return bool(np.all(np.abs(det) > 1e-9 * np.maximum(scale * scale, 1e-300)))


def _turn_in_place(
    model: ControlAffineModel,
    cfg: CirculationConfig,
    x: FloatArray,
    u: FloatArray,
    specs: SpecBatch,
    m_turn: FloatArray,
    *,
    robot_radius: float,
    position_indices: tuple[int, int],
    heading_index: int,
) -> tuple[FloatArray, np.ndarray]:
    """Deadlock escape of a robot that can turn in place: steer to the collision cone's edge.

    The reference's direction of travel (the heading, or its opposite when the
    commanded speed is negative) is blocked when its line enters a circle inflated
    by ``turn_margin_m`` within ``turn_lookahead_m``. A blocked reference keeps its speed
    command scaled by ``cos e`` and gets the yaw rate ``e / turn_time_s`` (within
    the box), where ``e`` is the angle from the direction of travel to the nearer
    edge of the circle's cone (inside the inflated circle: to its tangent). So a
    robot driving at an obstacle slows, turns to graze the cone and drives past
    along it, instead of being braked to a stop on the line to the obstacle,
    where no input moves ``ψ₁`` in the first instant. The turn is computed as
    ``(v̇_x, θ̇)`` and mapped to the controls through the model's input matrix,
    so the Point (``[c_v, c_ω]``) and the differential-drive Car (``[c_l, c_r]``)
    share it; when the box cannot hold both, the turn wins and the drive part is
    scaled down.
    """
    n_env = x.shape[0]
    out = np.array(u, dtype=np.float64, copy=True)
    kc = specs.num_circles
    # the drive part of v̇_x = −r·v + (M·u)_0 has the sign of the commanded direction of travel
    drive = np.einsum("ni,ni->n", m_turn[:, 0, :], u)
    moving = drive != 0
    if not moving.any():
        return out, np.zeros(n_env, dtype=bool)
    back = drive < 0
    px, py = x[:, position_indices[0]], x[:, position_indices[1]]
    phi = x[:, heading_index] + np.where(back, math.pi, 0.0)
    cone = _Cone.of(px, py, phi, specs.data[:, :kc, :], robot_radius + cfg.turn_margin_m, cfg.turn_lookahead_m, moving)
    blocked: np.ndarray = np.asarray(cone.blocked.any(axis=1))
    if not blocked.any():
        return out, blocked
    b = np.flatnonzero(blocked)
    k = np.argmin(np.where(cone.blocked[b], cone.entry[b], np.inf), axis=1)  # the nearest entry
    c_cross, c_dist, c_r = cone.cross[b, k], cone.dist[b, k], cone.r_hit[b, k]
    beta = np.arctan2(cone.wy[b, k], cone.wx[b, k])
    half = np.arcsin(np.clip(c_r / np.maximum(c_dist, 1e-12), 0.0, 1.0))
    sigma = np.where(np.abs(c_cross) > 1e-9, -np.sign(c_cross), cfg.sense)  # +1: turn left, centre on the right
    err = np.mod(beta + sigma * half - phi[b] + math.pi, 2.0 * math.pi) - math.pi
    zeros = np.zeros(b.size)
    inv = np.linalg.inv(m_turn[b])
    u_turn = np.einsum("nij,nj->ni", inv, np.stack([zeros, err / cfg.turn_time_s], axis=1))
    u_drive = np.einsum("nij,nj->ni", inv, np.stack([drive[b] * np.maximum(np.cos(err), 0.0), zeros], axis=1))
    bounds = model.control_bounds
    lo, hi = bounds.lower_array, bounds.upper_array
    # the turn alone, shrunk uniformly into the box (keeps its direction), then as much drive as fits
    with np.errstate(divide="ignore", invalid="ignore"):
        t_scale = np.min(np.where(u_turn > hi, hi / u_turn, np.where(u_turn < lo, lo / u_turn, 1.0)), axis=1)
    u_turn = u_turn * np.clip(t_scale, 0.0, 1.0)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(u_drive > 0, (hi - u_turn) / u_drive, np.where(u_drive < 0, (lo - u_turn) / u_drive, np.inf))
    s_drive = np.clip(np.min(room, axis=1), 0.0, 1.0)
    out[b] = np.clip(u_turn + s_drive[:, None] * u_drive, lo, hi)  # a box without 0 in it: still inside
    return out, blocked
