"""Typed interfaces every resdob package shares.

``dynamics``, ``estimation``, ``learning`` and ``safety`` depend on this package
only and meet through these Protocols and frozen dataclasses.
"""

from resdob.core.config import (
    add_config_arguments,
    config_from_args,
    config_from_dict,
    config_to_dict,
    option,
)
from resdob.core.estimation import (
    DisturbanceEstimate,
    DisturbanceObserver,
    ResidualJacobian,
    ResidualModel,
    TransitionBatch,
    ZeroResidual,
)
from resdob.core.jsonenc import dumps as json_dumps
from resdob.core.jsonenc import json_float, to_jsonable
from resdob.core.model import ControlAffineModel, ControlBounds, Plant, Policy, xdot
from resdob.core.names import METHOD_NAMES, MethodName
from resdob.core.records import Clock, EnvStep, ManualClock, MonotonicClock, SafetyStep
from resdob.core.safety import (
    AnyBatchSafetyFilter,
    BatchFilterOutcome,
    BatchSafetyFilter,
    Circle,
    FilterResult,
    HalfPlane,
    MovingCircle,
    SafetyContext,
    SafetyFilter,
    SafetySpec,
)
from resdob.core.types import (
    NS_PER_S,
    AnyArray,
    BoolArray,
    FloatArray,
    InvalidInputError,
    ResdobError,
    TimeNs,
    as_state,
    is_finite,
    ns_to_seconds,
    seconds_to_ns,
)
from resdob.core.vecenv import SpecArrays, VecEnv, VecEnvMeta, VecReset, VecStepResult

__all__ = [
    "METHOD_NAMES",
    "NS_PER_S",
    "AnyArray",
    "AnyBatchSafetyFilter",
    "BatchFilterOutcome",
    "BatchSafetyFilter",
    "BoolArray",
    "Circle",
    "Clock",
    "ControlAffineModel",
    "ControlBounds",
    "DisturbanceEstimate",
    "DisturbanceObserver",
    "EnvStep",
    "FilterResult",
    "FloatArray",
    "HalfPlane",
    "InvalidInputError",
    "ManualClock",
    "MethodName",
    "MonotonicClock",
    "MovingCircle",
    "Plant",
    "Policy",
    "ResdobError",
    "ResidualJacobian",
    "ResidualModel",
    "SafetyContext",
    "SafetyFilter",
    "SafetySpec",
    "SafetyStep",
    "SpecArrays",
    "TimeNs",
    "TransitionBatch",
    "VecEnv",
    "VecEnvMeta",
    "VecReset",
    "VecStepResult",
    "ZeroResidual",
    "add_config_arguments",
    "as_state",
    "config_from_args",
    "config_from_dict",
    "config_to_dict",
    "is_finite",
    "json_dumps",
    "json_float",
    "ns_to_seconds",
    "option",
    "seconds_to_ns",
    "to_jsonable",
    "xdot",
]
