"""resdob.safety: robust high-order CBF-QP safety filtering (RES-DOB-CBF).

* :class:`CBFFilter` — the filter (implements :class:`resdob.core.SafetyFilter`),
  single-environment :meth:`~CBFFilter.filter` and vectorised
  :meth:`~CBFFilter.filter_batch`.
* :func:`method_preset` / :data:`METHODS` — the paper's five methods as
  :class:`FilterConfig` presets of that one filter.
* Barriers (:func:`barrier`, scalar-generic) and HOCBF construction
  (:func:`detect_relative_degree`, :func:`analytic_rows`, :class:`SymbolicHOCBF`),
  public so the verifier can reuse them.
* The QP: :func:`solve_exact` (closed-form/enumeration, 1–2 controls, vectorised),
  :func:`solve_exact_2d` (the same for one environment in plain floats),
  :class:`OsqpQP` (warm-started OSQP) and :class:`OsqpBatch` (one per environment).
* The fused single-environment path: :class:`FusedStep` (the whole step), over the
  float kernels of :mod:`resdob.safety.fast` (:func:`fused_rows`, :func:`spec_barriers`).

See docs/SAFETY.md for the derivation; ``resdob perf --suite safety`` measures the speed.
"""

from resdob.safety.barriers import (
    BarrierTerms,
    SpecBatch,
    barrier,
    barrier_terms,
    circle_barrier,
    half_plane_barrier,
    pack_specs,
    spec_kinds,
)
from resdob.safety.circulation import CirculationConfig, circulate
from resdob.safety.config import FilterConfig
from resdob.safety.fast import fused_rows, solve_exact_2d, spec_barriers
from resdob.safety.filter import CBFFilter
from resdob.safety.fused import FusedStep
from resdob.safety.hocbf import (
    OutputTerms,
    Rows,
    SymbolicHOCBF,
    analytic_rows,
    detect_relative_degree,
    expand_alphas,
    output_terms,
)
from resdob.safety.presets import METHODS, method_preset
from resdob.safety.qp import ExactSolution, OsqpBatch, OsqpQP, normalise_rows, solve_exact
from resdob.safety.results import BatchFilterResult, ConstraintSet

__all__ = [
    "METHODS",
    "BarrierTerms",
    "BatchFilterResult",
    "CBFFilter",
    "CirculationConfig",
    "ConstraintSet",
    "ExactSolution",
    "FilterConfig",
    "FusedStep",
    "OsqpBatch",
    "OsqpQP",
    "OutputTerms",
    "Rows",
    "SpecBatch",
    "SymbolicHOCBF",
    "analytic_rows",
    "barrier",
    "barrier_terms",
    "circle_barrier",
    "circulate",
    "detect_relative_degree",
    "expand_alphas",
    "fused_rows",
    "half_plane_barrier",
    "method_preset",
    "normalise_rows",
    "output_terms",
    "pack_specs",
    "solve_exact",
    "solve_exact_2d",
    "spec_barriers",
    "spec_kinds",
]
