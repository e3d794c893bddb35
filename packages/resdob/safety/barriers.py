"""Barrier functions ``h(x, t)`` for the core safety specs.

Two forms of the same functions:

* scalar-generic :func:`barrier` / :func:`circle_barrier` / :func:`half_plane_barrier`,
  which run on floats, Drake ``AutoDiffXd`` and symbolic ``Expression`` values
  (the verifier and the symbolic HOCBF builder use these), and
* the vectorised float kernel :func:`barrier_terms`, which returns ``h``, its
  position gradient and Hessian and the obstacle velocity for a whole batch of
  environments at once (the filter's hot path).

Conventions: ``h ≥ 0`` is safe. Circles (static or moving) use the paper's
``h = ‖p − c(t)‖ − r_i − r_p``; walls use ``h = n·p − offset − r_p``. A moving
circle's centre is ``c(t) = c + v·t`` with ``t`` in seconds *relative to the
context's time*, so ``t = 0`` is "now".
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from resdob.core import Circle, FloatArray, HalfPlane, InvalidInputError, MovingCircle, SafetyContext, SafetySpec

__all__ = [
    "BarrierTerms",
    "SpecBatch",
    "barrier",
    "barrier_terms",
    "circle_barrier",
    "half_plane_barrier",
    "pack_specs",
    "spec_kinds",
]

_DIST_EPS = 1e-9


def circle_barrier(p: Any, center: Any, radius: float, robot_radius: float) -> Any:
    """``‖p − center‖ − radius − robot_radius`` for a 2-vector ``p`` (scalar-generic)."""
    dx = p[0] - center[0]
    dy = p[1] - center[1]
    with np.errstate(all="ignore"):  # numpy's float flags misfire on AutoDiff/symbolic objects
        return np.sqrt(dx * dx + dy * dy) - (radius + robot_radius)


def half_plane_barrier(p: Any, normal: Sequence[float], offset: float, robot_radius: float) -> Any:
    """``n·p − offset − robot_radius`` for a 2-vector ``p`` (scalar-generic)."""
    return normal[0] * p[0] + normal[1] * p[1] - (offset + robot_radius)


def barrier(
    spec: SafetySpec,
    x: Any,
    t_s: Any = 0.0,
    *,
    robot_radius: float,
    position_indices: tuple[int, int] = (0, 1),
) -> Any:
    """``h(x, t)`` of one spec, scalar-generic in ``x`` and ``t_s``.

    Args:
        spec: A core :class:`Circle`, :class:`MovingCircle` or :class:`HalfPlane`.
        x: Full state (floats, AutoDiffXd or symbolic), shape ``(n,)``.
        t_s: Seconds since the context's time (moves a :class:`MovingCircle`).
        robot_radius: ``r_p`` in metres.
        position_indices: Where ``p_W = (x, y)`` sits in the state.
    """
    p = (x[position_indices[0]], x[position_indices[1]])
    if isinstance(spec, MovingCircle):
        c = (spec.center[0] + spec.velocity[0] * t_s, spec.center[1] + spec.velocity[1] * t_s)
        return circle_barrier(p, c, spec.radius, robot_radius)
    if isinstance(spec, Circle):
        return circle_barrier(p, spec.center, spec.radius, robot_radius)
    if isinstance(spec, HalfPlane):
        return half_plane_barrier(p, spec.normal, spec.offset, robot_radius)
    raise InvalidInputError(f"barrier: unsupported spec {spec!r}")


_KIND_OF_TYPE: dict[type, str] = {Circle: "circle", MovingCircle: "circle", HalfPlane: "plane"}


def spec_kinds(specs: Sequence[SafetySpec]) -> tuple[str, ...]:
    """``"circle"`` (static or moving) or ``"plane"`` per spec, in order."""
    kinds = _KIND_OF_TYPE
    try:
        return tuple([kinds[type(s)] for s in specs])
    except KeyError:
        pass
    out = []
    for s in specs:
        if isinstance(s, Circle | MovingCircle):
            out.append("circle")
        elif isinstance(s, HalfPlane):
            out.append("plane")
        else:
            raise InvalidInputError(f"unsupported safety spec {s!r}")
    return tuple(out)


@dataclass(frozen=True)
class SpecBatch:
    """The specs of ``N`` environments packed into one array (same kinds in each).

    ``data[e, j]`` is ``(cx, cy, vx, vy, r)`` for the ``num_circles`` circles
    (static ones have zero velocity) followed by ``(nx, ny, 0, 0, offset)`` for the
    planes. ``order`` maps a spec's position in the caller's sequence to its row
    here, so barrier values and constraint indices come back in the caller's order.
    Build it with :func:`pack_specs` or :meth:`from_arrays`.

    Attributes:
        data: ``(N, K, 5)`` float64.
        num_circles: ``Kc``; the remaining ``K − Kc`` rows are planes.
        order: ``(K,)``.
    """

    data: FloatArray
    num_circles: int
    order: np.ndarray

    def __post_init__(self) -> None:
        d = self.data
        if d.ndim != 3 or d.shape[2] != 5 or not 0 <= self.num_circles <= d.shape[1]:
            raise InvalidInputError(f"SpecBatch: data must be (N, K, 5) with 0 ≤ num_circles ≤ K, got {d.shape}")
        if self.order.shape != (d.shape[1],):
            raise InvalidInputError("SpecBatch: order must have one entry per spec")

    @classmethod
    def from_arrays(
        cls,
        circle_center: FloatArray,
        circle_velocity: FloatArray,
        circle_radius: FloatArray,
        plane_normal: FloatArray,
        plane_offset: FloatArray,
        order: np.ndarray | None = None,
    ) -> SpecBatch:
        """From per-kind arrays ``(N, Kc, 2)``, ``(N, Kc, 2)``, ``(N, Kc)``, ``(N, Kp, 2)``, ``(N, Kp)``.

        ``order`` defaults to circles first, then planes.
        """
        cc, cv, cr = (np.asarray(a, dtype=np.float64) for a in (circle_center, circle_velocity, circle_radius))
        pn, po = np.asarray(plane_normal, dtype=np.float64), np.asarray(plane_offset, dtype=np.float64)
        n, kc, kp = cc.shape[0], cc.shape[1], pn.shape[1]
        if cv.shape != (n, kc, 2) or cr.shape != (n, kc) or pn.shape != (n, kp, 2) or po.shape != (n, kp):
            raise InvalidInputError("SpecBatch.from_arrays: inconsistent array shapes")
        data = np.zeros((n, kc + kp, 5))
        data[:, :kc, 0:2], data[:, :kc, 2:4], data[:, :kc, 4] = cc, cv, cr
        data[:, kc:, 0:2], data[:, kc:, 4] = pn, po
        return cls(data, kc, np.arange(kc + kp) if order is None else np.asarray(order, dtype=np.intp))

    @property
    def num_envs(self) -> int:
        """``N``."""
        return int(self.data.shape[0])

    @property
    def num_specs(self) -> int:
        """``K``."""
        return int(self.data.shape[1])

    @property
    def circle_center(self) -> FloatArray:
        """``(N, Kc, 2)`` view."""
        return self.data[:, : self.num_circles, 0:2]

    @property
    def circle_velocity(self) -> FloatArray:
        """``(N, Kc, 2)`` view."""
        return self.data[:, : self.num_circles, 2:4]

    @property
    def circle_radius(self) -> FloatArray:
        """``(N, Kc)`` view."""
        return self.data[:, : self.num_circles, 4]

    @property
    def plane_normal(self) -> FloatArray:
        """``(N, Kp, 2)`` view."""
        return self.data[:, self.num_circles :, 0:2]

    @property
    def plane_offset(self) -> FloatArray:
        """``(N, Kp)`` view."""
        return self.data[:, self.num_circles :, 4]

    @functools.cached_property
    def identity_order(self) -> bool:
        """True when the caller's order already is ``[circles; planes]``."""
        o = self.order
        return bool(o.shape[0] == 0 or (o[0] == 0 and np.all(o[1:] > o[:-1])))

    def take(self, idx: np.ndarray) -> SpecBatch:
        """The sub-batch of environments ``idx``."""
        return SpecBatch(self.data[idx], self.num_circles, self.order)


_LAYOUT_CACHE: dict[tuple[str, ...], tuple[list[int], list[int], np.ndarray]] = {}


def _layout(kinds: tuple[str, ...]) -> tuple[list[int], list[int], np.ndarray]:
    lay = _LAYOUT_CACHE.get(kinds)
    if lay is None:
        circ_idx = [k for k, kind in enumerate(kinds) if kind == "circle"]
        plane_idx = [k for k, kind in enumerate(kinds) if kind == "plane"]
        order = np.empty(len(kinds), dtype=np.intp)
        order[circ_idx] = np.arange(len(circ_idx))
        order[plane_idx] = len(circ_idx) + np.arange(len(plane_idx))
        order.flags.writeable = False
        lay = (circ_idx, plane_idx, order)
        if len(_LAYOUT_CACHE) < 256:
            _LAYOUT_CACHE[kinds] = lay
    return lay


def pack_specs(specs_per_env: Sequence[Sequence[SafetySpec]] | Sequence[SafetyContext]) -> SpecBatch:
    """Pack ``N`` spec sequences (or contexts) with the same kind structure into a :class:`SpecBatch`.

    Raises:
        InvalidInputError: When the environments differ in number or kind of specs.
    """
    seqs = [c.specs if isinstance(c, SafetyContext) else c for c in specs_per_env]
    if not seqs:
        raise InvalidInputError("pack_specs: need at least one environment")
    kinds = spec_kinds(seqs[0])
    n = len(seqs)
    circ_idx, plane_idx, order = _layout(kinds)
    kc, kp = len(circ_idx), len(plane_idx)
    if n > 1:
        for seq in seqs[1:]:
            if len(seq) != len(kinds) or spec_kinds(seq) != kinds:
                raise InvalidInputError("pack_specs: every environment needs the same kinds of specs in the same order")
    zero = (0.0, 0.0)
    rows = []
    for seq in seqs:
        for k in circ_idx:
            c = seq[k]
            rows.append((*c.center, *(c.velocity if isinstance(c, MovingCircle) else zero), c.radius))  # type: ignore[union-attr]
        for k in plane_idx:
            p = seq[k]
            rows.append((*p.normal, 0.0, 0.0, p.offset))  # type: ignore[union-attr]
    data = np.array(rows, dtype=np.float64).reshape(n, kc + kp, 5)
    return SpecBatch(data, kc, order)


@dataclass(frozen=True)
class BarrierTerms:
    """Barrier data of ``N × K`` specs in the internal order ``[circles; planes]``.

    Every barrier here is ``h(y − c(t))`` with gradient ``n = ∂h/∂y`` and Hessian
    ``(I − n nᵀ)/d`` for circles (``d`` the centre distance), 0 for walls; so
    ``inv_d`` (0 for walls) is all that is needed of the Hessian.

    Attributes:
        h: Barrier values, ``(N, K)``.
        nx, ny: ``∂h/∂y``, ``(N, K)`` each.
        inv_d: ``1/d`` for circles, 0 for walls, ``(N, K)``.
        vx, vy: Obstacle velocity ``v_WO`` (0 for static ones and walls), ``(N, K)`` each.
        order: Row of each caller-order spec in the internal order, ``(K,)``.
    """

    h: FloatArray
    nx: FloatArray
    ny: FloatArray
    inv_d: FloatArray
    vx: FloatArray
    vy: FloatArray
    order: np.ndarray


def barrier_terms(y: FloatArray, specs: SpecBatch, robot_radius: float) -> BarrierTerms:
    """Barrier values and derivatives for positions ``y (N, 2)`` (vectorised).

    At a circle's exact centre the gradient is set to zero: the constraint then
    cannot be met and the filter's slack reports it.
    """
    d = specs.data
    kc = specs.num_circles
    n_env, k = d.shape[0], d.shape[1]
    yx = y[:, 0:1]
    yy = y[:, 1:2]
    h = np.empty((n_env, k))
    nx = np.empty((n_env, k))
    ny = np.empty((n_env, k))
    inv = np.zeros((n_env, k))
    c = d[:, :kc]
    ex = yx - c[..., 0]
    ey = yy - c[..., 1]
    dist = np.sqrt(ex * ex + ey * ey)  # cheaper than hypot; overflows only beyond 1e154 m
    ic = inv[:, :kc]
    np.divide(1.0, np.maximum(dist, _DIST_EPS), out=ic)
    np.subtract(dist, c[..., 4] + robot_radius, out=h[:, :kc])
    np.multiply(ex, ic, out=nx[:, :kc])
    np.multiply(ey, ic, out=ny[:, :kc])
    p = d[:, kc:]
    pnx, pny = p[..., 0], p[..., 1]
    h[:, kc:] = pnx * yx + pny * yy - (p[..., 4] + robot_radius)
    nx[:, kc:] = pnx
    ny[:, kc:] = pny
    return BarrierTerms(h=h, nx=nx, ny=ny, inv_d=inv, vx=d[..., 2], vy=d[..., 3], order=specs.order)
