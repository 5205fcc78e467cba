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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1])
    args = parser.parse_args(argv)
    root = args.root.resolve()
    lint = Path(sys.executable).with_name("lint-imports")
    with tempfile.TemporaryDirectory(prefix="rendezvous-imports-") as tmp:
        assemble(root, Path(tmp))
        env = {**os.environ, "PYTHONPATH": tmp}
        return subprocess.run([str(lint), str(root / "pyproject.toml"), "--no-cache"],
                              cwd=tmp, env=env).returncode


if __name__ == "__main__":
    sys.exit(main())
