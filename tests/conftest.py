"""Shared fixtures: paths to the repository's configs and a helper to run the CLI in-process."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port nothing listens on now (UDP by default; socket.SOCK_STREAM for TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def configs() -> Path:
    return CONFIGS


@pytest.fixture
def run_cli(capsys):
    """Run `rendezvous ARGS...` in-process; returns (exit status, stdout, stderr)."""
    from rendezvous.cli.main import main

    def run(*args: str) -> tuple[int, str, str]:
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse errors
            code = int(exc.code or 0)
        out, err = capsys.readouterr()
        return code, out, err

    return run
