"""The data files shipped with rendezvous: the scenario configs and aircraft models (package data of
`rendezvous.configs`, found with importlib.resources, so they are there in a checkout and a wheel)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def configs_dir() -> Path:
    """The folder of the shipped scenario files (`configs/` in a checkout)."""
    return Path(str(resources.files("rendezvous.configs")))


def config_path(name: str) -> Path:
    """A shipped scenario by file name, e.g. `config_path("paper-v-j3cub.toml")`."""
    return configs_dir() / name


def aircraft_dir() -> Path:
    """The folder of the project's own JSBSim aircraft (`configs/aircraft/NAME/NAME.xml`)."""
    return configs_dir() / "aircraft"
