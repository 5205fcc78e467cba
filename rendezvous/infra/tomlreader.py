"""A strict reader over one TOML table: typed getters that name the file and dotted key on error.

Every section loader in `rendezvous.planner.scenario` (and the vehicles file) walks its table with
a `TableReader`; `finish()` rejects keys that no getter asked for, so a misspelt key never passes
silently. A misspelt key is named as unknown with the closest known key ("unknown key 'radiuss'
(did you mean 'radius'?)"), also when the key it stands for is required: the unknown key is
reported before the missing one. New sections are added by writing one more small function that
uses these getters.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rendezvous.infra.errors import ScenarioError

_MISSING = object()
SIMILAR = 0.75  # difflib ratio above which an unknown key is taken for a misspelling of a known one
# No quantity of a scenario or vehicles file (metres, seconds, m/s, degrees) is near this; larger
# magnitudes would overflow the planner's squares and products instead of being refused.
MAGNITUDE = 1e9


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return repr(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_finite(value: Any) -> bool:
    return _is_number(value) and math.isfinite(float(value))


def _within() -> str:
    return f"within +-{MAGNITUDE:g}"


class TableReader:
    """Reads typed values out of a TOML table and remembers which keys were used."""

    def __init__(self, table: Any, source: str | Path | None, path: str = "") -> None:
        self.source = str(source) if source is not None else "<scenario>"
        self.path = path
        if not isinstance(table, dict):
            raise ScenarioError(self.source, path or None, f"expected a table, got {_describe(table)}")
        self.table = table
        self._used: set[str] = set()

    # -- helpers -------------------------------------------------------------------------------
    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str | None, message: str) -> ScenarioError:
        return ScenarioError(self.source, self.key(name) if name else (self.path or None), message)

    def has(self, name: str) -> bool:
        return name in self.table

    def _raw(self, name: str, default: Any) -> Any:
        self._used.add(name)
        if name in self.table:
            return self.table[name]
        if default is _MISSING:
            # a misspelling of this key is the likelier mistake: name it before saying "missing"
            unknown = [k for k in self.table if k not in self._used]
            close = difflib.get_close_matches(name, unknown, n=1, cutoff=SIMILAR)
            if close:
                raise self.error(close[0], f"unknown key {close[0]!r} (did you mean {name!r}?)")
            raise self.error(name, "missing (required key)")
        return default

    # -- getters -------------------------------------------------------------------------------
    def string(self, name: str, default: Any = _MISSING, choices: tuple[str, ...] | None = None) -> str:
        value = self._raw(name, default)
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {_describe(value)}")
        if choices is not None and value not in choices:
            options = ", ".join(repr(c) for c in choices)
            raise self.error(name, f"expected one of {options}, got {value!r}")
        return value

    def number(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
        what: str = "a number",
    ) -> float:
        value = self._raw(name, default)
        return self._check_number(name, value, minimum=minimum, maximum=maximum,
                                  positive=positive, what=what)

    def _check_number(self, name: str, value: Any, *, minimum: float | None = None,
                      maximum: float | None = None, positive: bool = False,
                      what: str = "a number") -> float:
        if not _is_finite(value):
            raise self.error(name, f"expected {what}, got {_describe(value)}")
        value = float(value)
        if positive and value <= 0.0:
            raise self.error(name, f"expected a positive number, got {value:g}")
        if minimum is not None and value < minimum:
            raise self.error(name, f"expected a number >= {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            raise self.error(name, f"expected a number <= {maximum:g}, got {value:g}")
        if abs(value) > MAGNITUDE:  # the key's own limits first: they say more
            kind = "a positive number" if positive else what
            raise self.error(name, f"expected {kind} {_within()}, got {value:g}")
        return value

    def integer(self, name: str, default: Any = _MISSING, *, minimum: int | None = None,
                maximum: int | None = None) -> int:
        value = self._raw(name, default)
        if not isinstance(value, int) or isinstance(value, bool):
            raise self.error(name, f"expected an integer, got {_describe(value)}")
        if minimum is not None and value < minimum:
            raise self.error(name, f"expected an integer >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise self.error(name, f"expected an integer <= {maximum}, got {value}")
        return int(value)

    def boolean(self, name: str, default: Any = _MISSING) -> bool:
        value = self._raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"expected true or false, got {_describe(value)}")
        return value

    def vector(self, name: str, length: int | tuple[int, ...], default: Any = _MISSING,
               what: str | None = None) -> tuple[float, ...]:
        """A list of numbers of a given length (or one of several lengths)."""
        value = self._raw(name, default)
        lengths = (length,) if isinstance(length, int) else length
        want = what or (" or ".join(str(n) for n in lengths) + " numbers")
        if not isinstance(value, (list, tuple)) or len(value) not in lengths:
            raise self.error(name, f"expected a list of {want}, got {_describe(value)}")
        return tuple(self._item(f"{name}[{i}]", item) for i, item in enumerate(value))

    def _item(self, where: str, item: Any) -> float:
        """One number of a list or a table of rows: finite, within +-MAGNITUDE."""
        if not _is_finite(item):
            raise self.error(where, f"expected a number, got {_describe(item)}")
        if abs(float(item)) > MAGNITUDE:
            raise self.error(where, f"expected a number {_within()}, got {float(item):g}")
        return float(item)

    def interval(self, name: str, default: Any = _MISSING, *, positive: bool = False) -> tuple[float, float]:
        """A [min, max] pair with min < max."""
        lo, hi = self.vector(name, 2, default, what="2 numbers [min, max]")
        if not lo < hi:
            raise self.error(name, f"expected [min, max] with min < max, got [{lo:g}, {hi:g}]")
        if positive and lo <= 0.0:
            raise self.error(name, f"expected positive bounds, got [{lo:g}, {hi:g}]")
        return lo, hi

    def matrix(self, name: str, columns: int | tuple[int, ...], default: Any = _MISSING
               ) -> list[tuple[float, ...]]:
        value = self._raw(name, default)
        cols = (columns,) if isinstance(columns, int) else columns
        want = " or ".join(str(c) for c in cols)
        if not isinstance(value, list) or not value:
            raise self.error(name, f"expected a non-empty list of [{want} numbers] rows, got "
                                   f"{_describe(value)}")
        rows = []
        for i, row in enumerate(value):
            if not isinstance(row, list) or len(row) not in cols:
                raise self.error(f"{name}[{i}]", f"expected a list of {want} numbers, got "
                                                 f"{_describe(row)}")
            rows.append(tuple(self._item(f"{name}[{i}][{j}]", item) for j, item in enumerate(row)))
        return rows

    def table_reader(self, name: str, default: Any = _MISSING) -> TableReader | None:
        value = self._raw(name, default)
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.error(name, f"expected a table [{self.key(name)}], got {_describe(value)}")
        return TableReader(value, self.source, self.key(name))

    def array_of_tables(self, name: str, default: Any = _MISSING) -> list[TableReader]:
        value = self._raw(name, default)
        if not isinstance(value, list) or any(not isinstance(v, dict) for v in value):
            raise self.error(name, f"expected an array of tables [[{self.key(name)}]], got "
                                   f"{_describe(value)}")
        return [TableReader(v, self.source, f"{self.key(name)}[{i}]") for i, v in enumerate(value)]

    def section(self, name: str, load: Callable[[TableReader], Any], default: Any = _MISSING) -> Any:
        """Load an optional or required sub-table with `load`; `default` when absent."""
        if name not in self.table and default is not _MISSING:
            self._used.add(name)
            return default
        reader = self.table_reader(name)
        assert reader is not None
        result = load(reader)
        reader.finish()
        return result

    def finish(self) -> None:
        unknown = [k for k in self.table if k not in self._used]
        if unknown:
            close = difflib.get_close_matches(unknown[0], sorted(self._used), n=1, cutoff=SIMILAR)
            if close:
                raise self.error(unknown[0], f"unknown key {unknown[0]!r} (did you mean {close[0]!r}?)")
            known = ", ".join(sorted(self._used)) or "none"
            raise self.error(unknown[0], f"unknown key {unknown[0]!r} (known keys here: {known})")
