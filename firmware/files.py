"""Atomic file writes, the one way the project writes a file a reader may see half-done.

Temp file in the same directory, fsync, ``os.replace``, then fsync of the directory: a crash or SIGKILL
leaves either the old file or the new one, never a mix. Off the tick only.

Permissions are those ``open(path, "w")`` would give: an existing file keeps its mode, a new one gets
0666 minus the umask (``mkstemp`` alone would make every output 0600, unreadable to the group the other
logs are shared with).
"""

from __future__ import annotations

import json
import os
import stat
import tempfile


def current_umask() -> int:
    """The process umask, read without changing it where Linux shows it (``/proc/self/status``); elsewhere
    by setting and restoring it (for that instant another thread's new file would get umask 022)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def _mode_for(path: str) -> int:
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~current_umask()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    p = os.fspath(path)
    d = os.path.dirname(os.path.abspath(p))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.basename(p)[-16:], dir=d)
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), _mode_for(p))
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:
        dfd = os.open(d, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # some filesystems refuse a directory fsync; the rename itself is still atomic
        pass


def marked_span(text: str, begin: str, end: str, where: str = "the document") -> tuple[int, int]:
    """Where a generated block sits in a document: (just after ``begin``, the start of the ``end`` after it).
    The one home of the docs' BEGIN/END markers (the supervisor's table, the matrix, the cross-checks);
    ValueError names the markers and ``where`` when either is missing."""
    i = text.find(begin)
    j = text.find(end, i + len(begin)) if i >= 0 else -1
    if j < 0:
        raise ValueError(f"{where}: no {begin} ... {end} markers")
    return i + len(begin), j


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj, indent: int = 2, sort_keys: bool = False) -> None:
    """JSON without NaN/Infinity (they are not JSON): a non-finite value is an error, not a silent token."""
    atomic_write_text(path, json.dumps(obj, indent=indent, sort_keys=sort_keys, allow_nan=False) + "\n")
