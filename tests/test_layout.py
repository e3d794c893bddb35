"""Packaging and layering: every subpackage's path mirrors its import name, and
the stock ``lint-imports`` keeps the layer contract (and catches a deliberate
violation)."""

import importlib
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCE_ROOTS = ("packages", "sim", "hil", "verification", "firmware_bridge")
SUBPACKAGES = {
    "resdob.core": "packages",
    "resdob.dynamics": "packages",
    "resdob.estimation": "packages",
    "resdob.learning": "packages",
    "resdob.safety": "packages",
    "resdob.methods": "packages",
    "resdob.app": "packages",
    "resdob.sim": "sim",
    "resdob.hil": "hil",
    "resdob.firmware_bridge": "firmware_bridge",
    "resdob.verification": "verification",
}
LINT = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))


@pytest.mark.parametrize(("module", "root"), sorted(SUBPACKAGES.items()))
def test_subpackage_path_mirrors_its_import_name(module, root):
    mod = importlib.import_module(module)
    assert Path(mod.__file__).resolve() == ROOT / root / Path(*module.split(".")) / "__init__.py"


def test_resdob_is_one_namespace_over_the_source_roots():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    hatch = config["tool"]["hatch"]["build"]
    assert tuple(hatch["dev-mode-dirs"]) == SOURCE_ROOTS
    assert hatch["targets"]["wheel"]["packages"] == [f"{r}/resdob" for r in SOURCE_ROOTS]
    assert tuple(config["tool"]["mypy"]["mypy_path"]) == SOURCE_ROOTS
    for root in SOURCE_ROOTS:
        # PEP 420: no portion may own `resdob` itself, or the others vanish.
        assert not (ROOT / root / "resdob" / "__init__.py").exists()
    # Every folder under a root that holds Python code is a regular package.
    for root in SOURCE_ROOTS:
        for py in (ROOT / root / "resdob").glob("*/**/*.py"):
            assert (py.parent / "__init__.py").exists(), py


def _lint(cwd: Path, pythonpath: str | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    return subprocess.run(
        [LINT, "--no-cache", "--config", str(ROOT / "pyproject.toml")], cwd=cwd, env=env, capture_output=True, text=True
    )


def test_stock_lint_imports_keeps_the_contract():
    clean = _lint(ROOT)
    assert clean.returncode == 0, clean.stdout + clean.stderr
    assert "0 broken" in clean.stdout


@pytest.mark.parametrize(
    "probe",
    [
        "resdob.safety._probe:import resdob.dynamics",
        "resdob.dynamics._probe:from resdob.estimation import *",
        "resdob.core._probe:import resdob.safety",
        "resdob.learning._probe:import resdob.sim",
        "resdob.safety._probe:import resdob.methods",
        "resdob.methods._probe:import resdob.hil",
    ],
)
def test_lint_imports_catches_a_wrong_import(probe, tmp_path):
    # A copy of the source roots with one wrong import added; the sources stay untouched.
    for root in SOURCE_ROOTS:
        shutil.copytree(
            ROOT / root / "resdob", tmp_path / root / "resdob", ignore=shutil.ignore_patterns("__pycache__")
        )
    module, _, line = probe.partition(":")
    top = next(r for r in SOURCE_ROOTS if (tmp_path / r / Path(*module.split(".")[:2])).is_dir())
    (tmp_path / top / Path(*module.split("."))).with_suffix(".py").write_text(f'"""Layer probe."""\n\n{line}\n')
    broken = _lint(tmp_path, os.pathsep.join(str(tmp_path / r) for r in SOURCE_ROOTS))
    assert broken.returncode != 0
    assert module in broken.stdout
