"""Env registration without ``import resdob.sim``: the declared entry point and gymnasium 1.x's ``module:id``."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from importlib import import_module
from pathlib import Path

import gymnasium as gym

ROOT = Path(__file__).resolve().parents[2]


def test_entry_point_declared_in_pyproject_registers_every_id() -> None:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    target = data["project"]["entry-points"]["gymnasium.envs"]["resdob"]
    module, attr = target.split(":")
    register = getattr(import_module(module), attr)
    from resdob.sim import env_ids

    for env_id in env_ids():
        gym.registry.pop(env_id, None)
    register()
    register()  # idempotent: a second call (plugin + import) neither fails nor duplicates
    assert set(env_ids()) <= set(gym.registry)


def test_module_colon_id_makes_an_env_in_a_fresh_interpreter() -> None:
    code = (
        "import sys, gymnasium as gym\n"
        "assert 'resdob.sim' not in sys.modules\n"
        "env = gym.make('resdob.sim:resdob/PointGoal1-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, obs.shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("SafetyGymEnv")
