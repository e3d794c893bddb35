"""resdob.dynamics: nominal models, high-fidelity plants, disturbances, identification.

Nominal models (what the filter believes): :class:`PointNominal`,
:class:`CarNominal`, :class:`F110Nominal`. Plants (what the world does), built
on Pinocchio from the model files returned by :func:`model_path` and the pure
force laws in :mod:`resdob.dynamics.forces`: :class:`PointPlant`,
:class:`CarPlant`, :class:`F110Plant`, and :class:`BatchPlant` for many robots at once. Disturbances: :class:`Wind`,
:class:`ModelError`, :func:`lumped_disturbance`. The F1/10 car's steering and speed limits, shared by
simulator, filter and emulator: :mod:`resdob.dynamics.limits`. See docs/DYNAMICS.md.
"""

from resdob.dynamics.analysis import Departure, departure
from resdob.dynamics.disturbances import (
    PAPER_WIND_MAGNITUDE,
    PAPER_WIND_RATE_RAD_S,
    ModelError,
    Wind,
    lumped_disturbance,
)
from resdob.dynamics.forces import (
    ARRAY_OPS,
    GRAVITY,
    SCALAR_OPS,
    CarParams,
    F110Params,
    PointParams,
    Wrench,
    car_wrench,
    f110_wrench,
    friction_circle,
    generalized_force,
    pacejka_lateral,
    point_wrench,
)
from resdob.dynamics.limits import STEER_LIMIT_RAD, V_CMD_MAX, V_CMD_MIN
from resdob.dynamics.nominal import STATE_NAMES, CarNominal, F110Nominal, NominalModel, PointNominal
from resdob.dynamics.plants import (
    FORCE_LAWS,
    INITIAL_ACTUATOR,
    PLANTS,
    ROBOTS,
    BatchPlant,
    CarPlant,
    CarPlantConfig,
    F110Plant,
    F110PlantConfig,
    PointPlant,
    PointPlantConfig,
    model_path,
    pinocchio_model,
)
from resdob.dynamics.sysid import SysIdResult, identify, identify_from_transitions, physical_nominal

__all__ = [
    "ARRAY_OPS",
    "FORCE_LAWS",
    "GRAVITY",
    "INITIAL_ACTUATOR",
    "PAPER_WIND_MAGNITUDE",
    "PAPER_WIND_RATE_RAD_S",
    "PLANTS",
    "ROBOTS",
    "SCALAR_OPS",
    "STATE_NAMES",
    "STEER_LIMIT_RAD",
    "V_CMD_MAX",
    "V_CMD_MIN",
    "BatchPlant",
    "CarNominal",
    "CarParams",
    "CarPlant",
    "CarPlantConfig",
    "Departure",
    "F110Nominal",
    "F110Params",
    "F110Plant",
    "F110PlantConfig",
    "ModelError",
    "NominalModel",
    "PointNominal",
    "PointParams",
    "PointPlant",
    "PointPlantConfig",
    "SysIdResult",
    "Wind",
    "Wrench",
    "car_wrench",
    "departure",
    "f110_wrench",
    "friction_circle",
    "generalized_force",
    "identify",
    "identify_from_transitions",
    "lumped_disturbance",
    "model_path",
    "pacejka_lateral",
    "physical_nominal",
    "pinocchio_model",
    "point_wrench",
]
