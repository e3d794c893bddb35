"""Run import-linter's contracts (pyproject.toml) on resdob's layout.

grimp discovers a package's modules by walking the package's own folder, but
resdob's subpackages live in sibling folders (``packages/core`` → ``resdob.core``,
``sim`` → ``resdob.sim``). So this lays the sources out as one ``resdob/`` tree
in a temporary folder, following ``[tool.setuptools.package-dir]``, and lints
that. ``--probe MODULE:LINE`` adds a module with one line to the copy, so a
test can show that a wrong import is caught without touching the sources.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--probe", action="append", default=[], help="MODULE:LINE to add, e.g. 'resdob.safety.x:import resdob.dynamics'"
    )
    args = parser.parse_args()
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    package_dir: dict[str, str] = config["tool"]["setuptools"]["package-dir"]
    lint = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    with tempfile.TemporaryDirectory(prefix="resdob-lint-") as tmp:
        for package, folder in sorted(package_dir.items()):
            dest = Path(tmp, *package.split("."))
            dest.mkdir(parents=True, exist_ok=True)
            for src in (ROOT / folder).glob("**/*.py"):
                target = dest / src.relative_to(ROOT / folder)
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, target)
        for probe in args.probe:
            module, _, line = probe.partition(":")
            path = Path(tmp, *module.split(".")).with_suffix(".py")
            path.write_text(f'"""Layer probe."""\n\n{line}\n')
        env = {**os.environ, "PYTHONPATH": tmp + os.pathsep + os.environ.get("PYTHONPATH", "")}
        proc = subprocess.run([lint, "--no-cache", str(ROOT / "pyproject.toml")], cwd=tmp, env=env)
        return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())
