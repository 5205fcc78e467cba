"""Errors that mean "your input is wrong": they name the file, the field and what was expected.

The CLI turns every `InputError` into one line on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """A user-facing error about an input file, a field in it, or a command-line value."""

    def __init__(self, source: str | Path | None, key: str | None, message: str) -> None:
        self.source = str(source) if source is not None else None
        self.key = key
        self.message = message
        super().__init__(self.__str__())

    def __str__(self) -> str:
        parts = [p for p in (self.source, self.key) if p]
        prefix = ": ".join(parts)
        return f"{prefix}: {self.message}" if prefix else self.message


class ScenarioError(InputError):
    """A scenario TOML file is unreadable, incomplete, misspelt or inconsistent."""


class PlanError(InputError):
    """A plan.json is of another format, not converged, or inconsistent."""


def read_text(path: str | Path, error: type[InputError] = InputError) -> str:
    """A UTF-8 text file's contents, or `error` naming the file and why it cannot be read."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise error(p, None, "expected a UTF-8 text file") from None
    except OSError as exc:
        raise error(p, None, f"cannot read the file ({exc.strerror or exc})") from None
