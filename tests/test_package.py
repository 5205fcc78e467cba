"""One top-level name: `import rendezvous` brings no `planner`, `mav` or `sim` module of its own
and nothing heavy; every public name resolves; the shipped configs are package data. The slow test
installs the package (not editable) into a fresh venv outside the repository and runs the demo."""

from __future__ import annotations

import subprocess
import sys
import venv
from pathlib import Path

import pytest

import rendezvous
from rendezvous.infra.resources import config_path, configs_dir

ROOT = Path(__file__).resolve().parents[1]


def test_import_keeps_one_top_level_name(tmp_path):
    code = ("import sys, rendezvous; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'planner', 'mav', 'sim', 'numpy'}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_every_public_name_resolves():
    for name in rendezvous.__all__:
        assert getattr(rendezvous, name) is not None, name
    with pytest.raises(AttributeError):
        rendezvous.no_such_name  # noqa: B018


def test_configs_are_package_data():
    assert configs_dir().name == "configs"
    names = {p.name for p in configs_dir().glob("*.toml")}
    assert {"paper-v.toml", "paper-v-j3cub.toml", "paper-line.toml", "paper-column-j3cub.toml"} <= names
    assert rendezvous.load_scenario(config_path("paper-v.toml")).n == 7


@pytest.mark.slow
def test_wheel_install_outside_the_repository_runs_the_demo(tmp_path):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", str(ROOT)], check=True, cwd=tmp_path, timeout=900)
    code = ("import sys, rendezvous; print(rendezvous.__file__); "
            "print([m for m in sys.modules if m.split('.')[0] in ('planner', 'mav', 'sim')])")
    check = subprocess.run([str(py), "-c", code],
                           cwd=tmp_path, capture_output=True, text=True, check=True).stdout.split("\n")
    assert "site-packages" in check[0] and check[1] == "[]"
    demo = subprocess.run([str(env_dir / "bin" / "rendezvous"), "demo", "--out", str(tmp_path / "demo"),
                           "--quiet"], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert demo.returncode == 0, demo.stdout[-2000:] + demo.stderr[-2000:]
    assert (tmp_path / "demo" / "report.json").is_file()
