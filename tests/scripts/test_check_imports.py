"""The import contract holds on the tree as it is, and breaks when a core module imports argparse or
matplotlib, or a lower layer imports a higher one (each violation injected into a copy)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _script():
    spec = importlib.util.spec_from_file_location("check_imports", ROOT / "scripts" / "check_imports.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def check():
    return _script()


def test_the_tree_keeps_the_contract(check, tmp_path):
    check.assemble(ROOT, tmp_path)
    assert (tmp_path / "rendezvous" / "planner" / "scp.py").is_file()
    assert (tmp_path / "rendezvous" / "configs" / "paper-v.toml").is_file()
    result = check.lint(tmp_path, ROOT / "pyproject.toml", capture=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


@pytest.mark.parametrize("module, line, expected", [
    ("planner/dubins.py", "import argparse", "rendezvous.planner.dubins -> argparse"),
    ("mav/wire.py", "import matplotlib.pyplot", "rendezvous.mav.wire -> matplotlib"),
    ("sim/report.py", "from rendezvous.workflows import fly", "rendezvous.sim is not allowed to import "
                                                              "rendezvous.workflows"),
    ("planner/scenario.py", "import rendezvous.mav.links", "rendezvous.planner is not allowed to import "
                                                           "rendezvous.mav"),
    ("rendezvous/infra/output.py", "import rendezvous.cli.main", "rendezvous.infra is not allowed to "
                                                                 "import rendezvous.cli"),
])
def test_a_violation_breaks_the_contract(check, tmp_path, module, line, expected):
    check.assemble(ROOT, tmp_path)
    target = tmp_path / "rendezvous" / (module[len("rendezvous/"):] if module.startswith("rendezvous/")
                                        else module)
    target.write_text(target.read_text(encoding="utf-8") + f"\n{line}\n", encoding="utf-8")
    result = check.lint(tmp_path, ROOT / "pyproject.toml", capture=True)
    assert result.returncode != 0
    assert expected in result.stdout, result.stdout
