"""MAVLink2 message signing: the secret key, where it comes from, and turning it on for a link.

The key is read from a file (`--signing-key-file F`) or an environment variable
(`--signing-key-env VAR`). Its text is either the 32-byte key as 64 hex digits, or a passphrase,
hashed with SHA-256 to 32 bytes as MAVProxy's `signing setup PASSPHRASE` does (so a vehicle set
up from MAVProxy with the same passphrase agrees). Surrounding whitespace is ignored.

The key never leaves `SigningKey.secret`: its repr/str say only where it came from, errors name
the file or variable but never quote its content, and nothing here logs or writes it.

`configure_signing(mav, key, require=...)` turns signing on for a pymavlink `MAVLink` object
(`conn.mav` of a connection, or a vehicle endpoint's): outgoing messages are signed; incoming
unsigned (or wrongly signed, or replayed) messages are rejected when `require` is true, accepted
otherwise. Signing timestamps start from the wall clock (10 us units since 2015-01-01), as the
specification asks, so that peers accept a new stream.
"""

from __future__ import annotations

import hashlib
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rendezvous.infra.errors import InputError

_HEX = re.compile(r"^[0-9a-fA-F]{64}$")
SIGNING_EPOCH = 1420070400  # 2015-01-01 00:00:00 UTC


class SigningKeyError(InputError):
    """The signing key cannot be read or is empty."""


@dataclass(frozen=True)
class SigningKey:
    secret: bytes = field(repr=False)
    source: str = ""  # "file PATH" or "environment variable NAME"
    kind: str = "hex"  # "hex" or "passphrase"

    def __post_init__(self) -> None:
        if len(self.secret) != 32:
            raise ValueError("a MAVLink2 signing key has 32 bytes")

    def __repr__(self) -> str:
        return f"SigningKey(from {self.source or 'memory'}, {self.kind})"

    __str__ = __repr__


def key_from_text(text: str, source: str = "") -> SigningKey:
    """64 hex digits -> those 32 bytes; anything else -> SHA-256 of the passphrase."""
    text = text.strip()
    if not text:
        raise SigningKeyError(source or None, None,
                              "empty signing key: expected 64 hex digits or a passphrase")
    if _HEX.match(text):
        return SigningKey(bytes.fromhex(text), source, "hex")
    return SigningKey(hashlib.sha256(text.encode("utf-8")).digest(), source, "passphrase")


def key_from_passphrase(passphrase: str) -> SigningKey:
    return SigningKey(hashlib.sha256(passphrase.encode("utf-8")).digest(), "passphrase", "passphrase")


def load_signing_key(file: str | Path | None = None, env: str | None = None) -> SigningKey | None:
    """The key from a file or an environment variable (at most one of them); None if neither."""
    if file is not None and env is not None:
        raise SigningKeyError(None, None, "give the signing key either from a file or from an environment "
                                          "variable, not both")
    if file is not None:
        path = Path(file)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise SigningKeyError(path, None, "no such signing key file") from None
        except UnicodeDecodeError:
            raise SigningKeyError(path, None, "the signing key file is not text: expected 64 hex digits "
                                              "or a passphrase") from None
        except OSError as exc:
            raise SigningKeyError(path, None, f"cannot read the signing key file: {exc.strerror}") from None
        return key_from_text(text, f"file {path}")
    if env is not None:
        if env not in os.environ:
            raise SigningKeyError(f"environment variable {env}", None, "not set")
        return key_from_text(os.environ[env], f"environment variable {env}")
    return None


def signing_timestamp(now: float | None = None) -> int:
    """MAVLink2 signing timestamp (10 us units since 2015-01-01) for wall-clock time `now`."""
    now = time.time() if now is None else now
    return int(max(now - SIGNING_EPOCH, 0.0) * 100_000)


def configure_signing(mav: Any, key: SigningKey | bytes, *, require: bool = True, link_id: int = 0,
                      sign_outgoing: bool = True) -> None:
    """Sign outgoing messages of pymavlink `MAVLink` object `mav`; reject unsigned ones if `require`."""
    secret = key.secret if isinstance(key, SigningKey) else bytes(key)
    if len(secret) != 32:
        raise ValueError("a MAVLink2 signing key has 32 bytes")
    mav.signing.secret_key = secret
    mav.signing.sign_outgoing = sign_outgoing
    mav.signing.link_id = int(link_id) & 0xFF
    mav.signing.timestamp = max(int(getattr(mav.signing, "timestamp", 0) or 0), signing_timestamp())
    mav.signing.allow_unsigned_callback = None if require else (lambda _mav, _msg_id: True)
