"""resdob.methods: the paper's five methods, and the one builder of their safety layer.

Training, evaluation, the car harness and log replay all assemble observer,
residual model and filter here, from one :class:`SafetyOptions` (one set of
option names, units and defaults). What differs between a simulated robot and
the F1/10 car — the nominal model, its radius and the control period — is an
argument of :func:`build_safety_layer`, not an option.

This layer sits above ``dynamics | estimation | learning | safety`` (it
composes them) and below ``sim | firmware_bridge``, so ``resdob.hil`` and
``resdob.app`` can both use it.
"""

from resdob.methods.layer import (
    MEASURED_CLASSES,
    METHOD_HELP,
    METHODS,
    RESIDUAL_HELP,
    SAFETY_HELP,
    SAFETY_PREFIX,
    MeasuredClass,
    MethodSpec,
    SafetyLayer,
    SafetyOptions,
    build_residual,
    build_safety_layer,
    check_input_model,
    default_residual_config,
    method_spec,
    resolved_options,
    robot_of,
    stored_safety_options,
)

__all__ = [
    "MEASURED_CLASSES",
    "METHODS",
    "METHOD_HELP",
    "RESIDUAL_HELP",
    "SAFETY_HELP",
    "SAFETY_PREFIX",
    "MeasuredClass",
    "MethodSpec",
    "SafetyLayer",
    "SafetyOptions",
    "build_residual",
    "build_safety_layer",
    "check_input_model",
    "default_residual_config",
    "method_spec",
    "resolved_options",
    "robot_of",
    "stored_safety_options",
]
