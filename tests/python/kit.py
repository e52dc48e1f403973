"""What the Python end-to-end tests share: the built binaries and a free loopback port.

The binaries are the debug builds in $CARGO_TARGET_DIR (scripts/test-all builds them before pytest runs).
"""

import os
import socket
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "debug"


def binary(path):
    """The built binary at `path` under the debug target folder, as a string for subprocess."""
    exe = TARGET / path
    assert exe.exists(), f"{exe} is missing: build it with scripts/test-all (or cargo build --workspace --bins --examples)"
    return str(exe)


def free_port():
    """A loopback port nothing listens on now (the OS picks it; the caller binds it next)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
