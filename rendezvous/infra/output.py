"""Writing outputs: JSON with numpy values, written atomically so that no half file is left.

Files are written to a temporary file beside the target and renamed over it, so a reader sees
the old file or the new one, never a part. They get the mode of any file the user creates
(0666 less the umask, 0644 usually), not mkstemp's 0600; `secret=True` keeps 0600. Output paths
are checked before any work starts (`check_output_dir`, `check_output_file`): a path that is a
file where a folder is wanted (or the reverse), a path under a file, or a folder that cannot be
written is an `OutputError` naming the path, and so is a write that fails (disk full, permission).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from rendezvous.infra.errors import InputError


class OutputError(InputError):
    """An output path that cannot be used or written: one line naming it."""


def to_jsonable(obj: Any) -> Any:
    """Numpy arrays and scalars to lists and floats; non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def _umask() -> int:
    """The process umask, read without changing it where Linux shows it (else set and restored)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode(secret: bool = False) -> int:
    """The mode of a new output file: 0600 for a secret, else 0666 less the umask."""
    return 0o600 if secret else 0o666 & ~_umask()


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_parent(path: Path, what: str) -> None:
    existing = _nearest_existing(path.parent)
    if not existing.is_dir():
        raise OutputError(path, None, f"cannot write the {what}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(path, None, f"cannot write the {what}: permission denied on {existing}")


def check_output_dir(path: str | Path, what: str = "output folder") -> Path:
    """`path` can be (or become) a writable folder, else `OutputError` naming it."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise OutputError(p, None, f"the {what} is a file, not a folder")
        if not os.access(p, os.W_OK | os.X_OK):
            raise OutputError(p, None, f"cannot write into the {what}: permission denied")
        return p
    _check_parent(p, what)
    return p


def check_output_file(path: str | Path, what: str = "output file") -> Path:
    """`path` can be (over)written as a file, else `OutputError` naming it."""
    p = Path(path)
    if p.is_dir():
        raise OutputError(p, None, f"the {what} is an existing folder: give a file name")
    if p.exists() and not os.access(p.parent, os.W_OK | os.X_OK):
        raise OutputError(p, None, f"cannot replace the {what}: permission denied on {p.parent}")
    _check_parent(p, what)
    return p


def write_text_atomic(path: str | Path, text: str, secret: bool = False) -> None:
    """Write `text` to `path` atomically (mode: `file_mode`); `OutputError` when it cannot be."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    except OSError as exc:
        raise OutputError(path, None, f"cannot write the file: {_why(exc)}") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, file_mode(secret))
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise OutputError(path, None, f"cannot write the file: {_why(exc)}") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: str | Path, obj: Any, indent: int | None = 1, secret: bool = False) -> None:
    write_text_atomic(path, json.dumps(to_jsonable(obj), indent=indent) + "\n", secret=secret)
