"""MAVLink verbs of the CLI, registered from their own modules: `export` (mav.export_cli) and
`upload` / `download` (mav.upload_cli), plus their benchmarks."""

from __future__ import annotations

import importlib
from typing import Any

VERB_MODULES = ("mav.export_cli", "mav.upload_cli")


def register(sub: Any, bench: Any) -> None:
    for name in VERB_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(sub, bench)
