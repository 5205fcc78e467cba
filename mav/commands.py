"""MAVLink verbs of the CLI, registered from their own modules: `export` (mav.export_cli) and
`upload` / `download` (mav.upload_cli), plus their benchmarks."""

from __future__ import annotations

from typing import Any

from planner.cli import register_verbs

VERB_MODULES = ("mav.export_cli", "mav.upload_cli")


def register(sub: Any, bench: Any) -> None:
    register_verbs(VERB_MODULES, sub, bench)
