"""The `rendezvous` console script: one verb per stage, each registered by its own module.

Verbs live in the modules of `rendezvous.cli` named in VERB_MODULES; `rendezvous bench TARGET`
collects the benchmarks those modules register. Heavy libraries are imported inside the verbs,
so `rendezvous --help` stays fast. An `InputError` is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import Any

from rendezvous.infra.errors import InputError

# Modules that register verbs: each has register(subparsers, bench_subparsers).
VERB_MODULES = tuple(f"rendezvous.cli.{name}" for name in
                     ("plan", "export", "upload", "sitl", "fly", "envelope", "replan", "campaign"))


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def register_verbs(module_names: Sequence[str], sub: Any, bench: Any) -> None:
    """Import each module and let it add its verbs (`register(sub, bench)`)."""
    for name in module_names:
        importlib.import_module(name).register(sub, bench)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rendezvous", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    bench = sub.add_parser("bench", help="benchmarks (timings against the stated targets)")
    bench_sub = bench.add_subparsers(dest="target", metavar="TARGET", parser_class=_Parser)
    bench.set_defaults(func=lambda args: bench.print_help() or 2)
    register_verbs(VERB_MODULES, sub, bench_sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        code = args.func(args)
    except InputError as exc:
        print(f"rendezvous: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rendezvous: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
