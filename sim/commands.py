"""SITL verbs of the CLI, registered from their own modules: `sitl` (sim.sitl_cli), `fly` and
`demo` (sim.fly_cli), `envelope` (sim.envelope_cli), plus their benchmarks."""

from __future__ import annotations

from typing import Any

from planner.cli import register_verbs

VERB_MODULES = ("sim.sitl_cli", "sim.fly_cli", "sim.envelope_cli")


def register(sub: Any, bench: Any) -> None:
    register_verbs(VERB_MODULES, sub, bench)
