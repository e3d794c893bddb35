"""Packaging and layering: every subpackage imports from its folder, and the
import-linter contract passes on the tree and catches a deliberate violation."""

import importlib
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {
    "resdob.core": "packages/core",
    "resdob.dynamics": "packages/dynamics",
    "resdob.estimation": "packages/estimation",
    "resdob.learning": "packages/learning",
    "resdob.safety": "packages/safety",
    "resdob.app": "packages/app",
    "resdob.sim": "sim",
    "resdob.hil": "hil",
    "resdob.firmware_bridge": "firmware_bridge",
    "resdob.verification": "verification",
}


@pytest.mark.parametrize(("module", "folder"), sorted(FOLDERS.items()))
def test_subpackage_imports_from_its_folder(module, folder):
    mod = importlib.import_module(module)
    assert Path(mod.__file__).resolve().parent == ROOT / folder


def test_every_package_folder_is_listed_in_pyproject():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = set()
    for package, folder in config["package-dir"].items():
        for init in (ROOT / folder).glob("**/__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            found.add(".".join((package, *rel.parts)))
    assert found == set(config["packages"])


def _lint_imports(*probes: str) -> subprocess.CompletedProcess[str]:
    args = [sys.executable, str(ROOT / ".ci/lint_imports.py")]
    for probe in probes:
        args += ["--probe", probe]
    return subprocess.run(args, cwd=ROOT, capture_output=True, text=True)


def test_import_contract_holds_on_the_tree():
    clean = _lint_imports()
    assert clean.returncode == 0, clean.stdout + clean.stderr
    assert "0 broken" in clean.stdout


@pytest.mark.parametrize(
    "probe",
    [
        "resdob.safety._probe:import resdob.dynamics",
        "resdob.dynamics._probe:from resdob.estimation import *",
        "resdob.core._probe:import resdob.safety",
        "resdob.learning._probe:import resdob.sim",
    ],
)
def test_import_contract_catches_a_wrong_import(probe):
    broken = _lint_imports(probe)
    assert broken.returncode != 0
    assert probe.split(":")[0] in broken.stdout
