"""Atomic file writes: a result file is either the old one or the complete new one, never half-written."""

from __future__ import annotations

import os
import secrets


def write_atomic(path, data: bytes | str) -> None:
    """Write ``data`` (bytes, or text written as UTF-8) to ``path`` atomically.

    The bytes go to a fresh file in the target's directory, flushed to disk, which then
    replaces ``path`` (``os.replace``); an interrupted write leaves the old file and no
    temporary behind. The file is created with mode 0o666 less the umask, as ``open`` does.
    """
    if isinstance(data, str):
        data = data.encode("utf-8")
    path = os.fspath(path)
    tmp = os.path.join(os.path.dirname(path) or ".", f".{os.path.basename(path)}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
