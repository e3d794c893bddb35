"""resdob.estimation: the disturbance observer with a residual prior, its error bound and the robust CBF margin.

Depends on :mod:`resdob.core` only. See docs/ESTIMATION.md.
"""

from resdob.estimation.bound import BoundCoefficients, DisturbanceAssumptions, bound_coefficients, error_bound
from resdob.estimation.config import ObserverConfig
from resdob.estimation.held_input import HeldInputClass, input_jump_bound
from resdob.estimation.input_lag import InputLag, LaggedInputObserver, RowBoundObserver
from resdob.estimation.margin import robust_disturbance_term, robust_margin
from resdob.estimation.observer import DisturbanceObserver
from resdob.estimation.stats import ObserverStats

__all__ = [
    "BoundCoefficients",
    "DisturbanceAssumptions",
    "DisturbanceObserver",
    "HeldInputClass",
    "InputLag",
    "LaggedInputObserver",
    "ObserverConfig",
    "ObserverStats",
    "RowBoundObserver",
    "bound_coefficients",
    "error_bound",
    "input_jump_bound",
    "robust_disturbance_term",
    "robust_margin",
]
