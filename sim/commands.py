"""SITL verbs of the CLI, registered from their own modules: `sitl` (sim.sitl_cli), `fly` and
`demo` (sim.fly_cli), `envelope` (sim.envelope_cli), plus their benchmarks."""

from __future__ import annotations

import importlib
from typing import Any

VERB_MODULES = ("sim.sitl_cli", "sim.fly_cli", "sim.envelope_cli")


def register(sub: Any, bench: Any) -> None:
    for name in VERB_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(sub, bench)
