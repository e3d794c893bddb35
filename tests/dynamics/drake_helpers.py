"""Shared helpers for the dynamics tests: a Drake rollout of the same model file and force law."""

from __future__ import annotations

import math

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator

from resdob.dynamics import FORCE_LAWS, INITIAL_ACTUATOR, generalized_force, model_path


def drake_plant(robot: str) -> MultibodyPlant:
    """A continuous-time MultibodyPlant loaded from the robot's model file."""
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(model_path(robot)))
    plant.Finalize()
    return plant


def drake_rollout(
    robot: str,
    params: object,
    x0: np.ndarray,
    commands: np.ndarray,
    dt_s: float,
    substep_s: float,
    *,
    use_simulator: bool,
) -> np.ndarray:
    """Integrate the robot in Drake with the same force law; states (nominal layout) after each command.

    ``use_simulator=True`` integrates the multibody state with Drake's own
    error-controlled RK3 (inputs held over each sub-step); ``False`` takes
    Drake's time derivatives into the same semi-implicit Euler the Pinocchio
    plant uses, which isolates the rigid-body dynamics from the integrator.
    """
    plant = drake_plant(robot)
    ctx = plant.CreateDefaultContext()
    law = FORCE_LAWS[robot]
    px, py, th, vx, vy, om = (float(v) for v in x0)
    c, s = math.cos(th), math.sin(th)
    plant.SetPositions(ctx, [px, py, th])
    plant.SetVelocities(ctx, [c * vx - s * vy, s * vx + c * vy, om])
    act = list(INITIAL_ACTUATOR[robot](params, vx, om))
    port = plant.get_applied_generalized_force_input_port()
    sim = None
    if use_simulator:
        sim = Simulator(plant, ctx)
        integ = sim.get_mutable_integrator()
        integ.set_target_accuracy(1e-9)
        sim.Initialize()
    n_sub = max(1, round(dt_s / substep_s))
    h = dt_s / n_sub
    out = []
    t = 0.0
    for u in commands:
        for _ in range(n_sub):
            q = plant.GetPositions(ctx)
            v = plant.GetVelocities(ctx)
            c, s = math.cos(q[2]), math.sin(q[2])
            bvx, bvy = c * v[0] + s * v[1], -s * v[0] + c * v[1]
            w = law(params, bvx, bvy, v[2], tuple(act), (float(u[0]), float(u[1])))
            port.FixValue(ctx, np.array(generalized_force(w, c, s)))
            if sim is not None:
                t += h
                sim.AdvanceTo(t)
            else:
                vdot = plant.EvalTimeDerivatives(ctx).CopyToVector()[3:]
                v_new = v + h * vdot
                plant.SetVelocities(ctx, v_new)
                plant.SetPositions(ctx, q + h * v_new)
            for i, rate in enumerate(w.act_dot):
                act[i] += h * rate
        q = plant.GetPositions(ctx)
        v = plant.GetVelocities(ctx)
        c, s = math.cos(q[2]), math.sin(q[2])
        wrapped = math.atan2(math.sin(q[2]), math.cos(q[2]))
        out.append([q[0], q[1], wrapped, c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])
    return np.asarray(out)
