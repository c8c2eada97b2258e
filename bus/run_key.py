"""The run key: 32 random bytes, hex in a file only its owner reads (decisions D3).

`dnmpc up` writes a fresh one per run and hands its path (never the key) to
its children with ``--key-file``; deployments mount it from a secret.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

from bus.envelope import KEY_BYTES, check_key


def write_key_file(path: Path) -> Path:
    """A fresh random run key at ``path``, created with mode 0600 (it must not exist)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(KEY_BYTES) + "\n")
    return path


def read_key_file(path: str | Path) -> bytes:
    """The key in ``path`` (hex, surrounding white space ignored); one clear line if it is not one."""
    try:
        text = Path(path).read_text().strip()
    except OSError as exc:
        raise ValueError(f"--key-file {path}: cannot read it ({exc.strerror})") from None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise ValueError(f"--key-file {path}: expected hex digits (dnmpc up writes {2 * KEY_BYTES})") from None
    try:
        return check_key(key)
    except ValueError as exc:
        raise ValueError(f"--key-file {path}: {exc}") from None
