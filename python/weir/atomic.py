"""Atomic file writes: a reader sees the old file or the new one, never half.

The data goes to a hidden temporary name in the same folder, is flushed and
fsync'ed, then renamed over the target with ``os.replace``.
"""
from __future__ import annotations

import os
from pathlib import Path


def temp_name(path: Path) -> Path:
    """The temporary name ``write_atomic`` uses for ``path``: ``.NAME.tmp`` beside it."""
    return path.with_name(f".{path.name}.tmp")


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` in one write, then rename it into place.

    If anything fails (or is interrupted) the temporary file is removed and
    ``path`` is left as it was.
    """
    path = Path(path)
    tmp = temp_name(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
