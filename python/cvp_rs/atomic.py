"""Outputs written atomically: a failure leaves nothing half-written and no input is touched."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import FileFormatError

# Read once: os.umask can only be read by setting it, which would race with other threads.
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def write_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Writes `data` to a temporary file beside `path`, then renames it into place."""
    out = Path(path)
    if not out.parent.exists():
        raise FileFormatError(f"{out}: cannot write: directory {out.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())  # the rename must never expose a file whose data is not on disk
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp creates 0600; outputs are ordinary files
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return out
