"""The import contract: lays the package out as it installs (`[tool.setuptools.package-dir]` of
pyproject.toml) in a temporary folder and runs import-linter's `lint-imports` on it.

    python scripts/check_imports.py [--root DIR]

The folders `planner/`, `mav/`, `sim/` sit at the top of the repository but install as
`rendezvous.planner` and so on; import-linter finds packages on the file system, so it is given
that installed shape. Exit status is lint-imports' own (0: every contract kept).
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


def assemble(root: Path, target: Path) -> None:
    """Copy each mapped package folder of `root` to where it installs under `target`."""
    config = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))
    mapping = config["tool"]["setuptools"]["package-dir"]
    for package, folder in sorted(mapping.items(), key=lambda kv: kv[0].count(".")):
        dest = target.joinpath(*package.split("."))
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copytree(root / folder, dest, dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


def lint(tree: Path, config: Path, capture: bool = False) -> subprocess.CompletedProcess:
    """Run lint-imports with `config` on an assembled `tree` (see `assemble`)."""
    lint = Path(sys.executable).with_name("lint-imports")
    found = lint if lint.exists() else (shutil.which("lint-imports") or lint)
    command = [str(found), str(config), "--no-cache"]
    return subprocess.run(command, cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)},
                          capture_output=capture, text=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1])
    args = parser.parse_args(argv)
    root = args.root.resolve()
    with tempfile.TemporaryDirectory(prefix="rendezvous-imports-") as tmp:
        assemble(root, Path(tmp))
        return lint(Path(tmp), root / "pyproject.toml").returncode


if __name__ == "__main__":
    sys.exit(main())
