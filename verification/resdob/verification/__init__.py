"""resdob.verification: certificates and falsification of the safety layer's assumptions.

* :mod:`~resdob.verification.dob_reachability` — the DOB estimation error is
  linear in the disturbance trajectory; its worst case over the declared class
  (a Drake LP/SOCP) against the analytic ``γ(T)``.
* :mod:`~resdob.verification.sos` (with :mod:`~resdob.verification.polynomial`)
  — SOS certificates (Drake + Clarabel/CSDP/SCS) that the robust HOCBF QP is
  feasible on a boundary layer of the safe set, trig terms handled exactly.
* :mod:`~resdob.verification.falsify` and :mod:`~resdob.verification.strategies`
  — hypothesis search for exits from the safe set in the closed loop (plant +
  observer + filter), failing cases saved as replayable JSON.
* :mod:`~resdob.verification.suite` / :mod:`~resdob.verification.report` —
  the checks at the project's settings and the markdown/JSON report behind
  ``resdob verify``. See docs/VERIFICATION.md.
"""

from resdob.verification.dob_reachability import (
    DisturbanceClass,
    DobReachResult,
    ErrorMaps,
    ReachabilityConfig,
    analytic_gamma,
    paper_error_maps,
    probe_observer_maps,
    worst_case_error,
)
from resdob.verification.falsify import (
    FalsificationCase,
    LoopSettings,
    Outcome,
    SearchResult,
    load_case,
    replay,
    save_case,
    search,
    simulate,
)
from resdob.verification.polynomial import Fraction, Polynomializer
from resdob.verification.report import CheckRecord, Report
from resdob.verification.sos import CbfScenario, HocbfTerms, SosConfig, SosResult, certify, hocbf_terms
from resdob.verification.suite import (
    ROBOTS,
    VerifySettings,
    ZeroModel,
    cbf_scenarios,
    cbf_validity_checks,
    dob_bound_checks,
    gamma_at,
    invariance_checks,
)

__all__ = [
    "ROBOTS",
    "CbfScenario",
    "CheckRecord",
    "DisturbanceClass",
    "DobReachResult",
    "ErrorMaps",
    "FalsificationCase",
    "Fraction",
    "HocbfTerms",
    "LoopSettings",
    "Outcome",
    "Polynomializer",
    "ReachabilityConfig",
    "Report",
    "SearchResult",
    "SosConfig",
    "SosResult",
    "VerifySettings",
    "ZeroModel",
    "analytic_gamma",
    "cbf_scenarios",
    "cbf_validity_checks",
    "certify",
    "dob_bound_checks",
    "gamma_at",
    "hocbf_terms",
    "invariance_checks",
    "load_case",
    "paper_error_maps",
    "probe_observer_maps",
    "replay",
    "save_case",
    "search",
    "simulate",
    "worst_case_error",
]
