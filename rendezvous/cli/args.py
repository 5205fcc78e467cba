"""Argument types shared by the CLI verbs: numbers within bounds, with argparse's error messages."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def number(minimum: float | None = None, maximum: float | None = None, *, above: bool = False,
           what: str | None = None, integer: bool = False) -> Callable[[str], float]:
    """An argparse `type=`: a finite number >= minimum (> minimum with `above`) and <= maximum."""
    if what is None:
        if minimum is not None and maximum is not None:
            what = f"a number in {minimum:g}..{maximum:g}"
        elif minimum is not None:
            what = f"a number {'>' if above else '>='} {minimum:g}"
        else:
            what = "a number"

    def parse(text: str) -> float:
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        ok = math.isfinite(v)
        if ok and minimum is not None:
            ok = v > minimum if above else v >= minimum
        if ok and maximum is not None:
            ok = v <= maximum
        if not ok:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v

    return parse


positive = number(0.0, above=True, what="a positive number")
nonnegative = number(0.0, what="a number >= 0")
