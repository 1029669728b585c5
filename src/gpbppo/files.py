"""Files that are never seen half written, and run directories held by one process at a time.

Every output of the package goes through ``atomic_write_bytes`` / ``atomic_write_text``: the
data is written to a temporary file in the target's folder, fsynced, renamed over the target
(``os.replace``, atomic on POSIX) and the folder fsynced, so a reader, or a process killed at
any moment, finds either the old complete file or the new complete one. The file gets the
mode an ordinary ``open(path, "w")`` would give (``0o666`` less the umask), not the ``0600``
of ``mkstemp``. A kill between the temporary's creation and its rename leaves the temporary
(``.<name>.<random>.tmp``) behind; ``clean_stale_temporaries`` removes them where the one
writer of a folder (the holder of its ``run_lock``) opens it.

``run_lock(dir)`` is an exclusive ``flock`` on ``dir/.lock`` holding the holder's PID: a second
trainer of the same run directory is refused with that PID. The kernel drops the lock when
the process ends, however it ends (SIGKILL included), so a crash never leaves a run locked.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

TMP_SUFFIX = ".tmp"
LOCK_FILE = ".lock"


def _umask() -> int:
    # os.umask can only be read by setting it; restored at once
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def fsync_dir(folder: Path) -> None:
    """Make a rename or unlink in ``folder`` durable (no-op where folders cannot be fsynced)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes | Callable[[BinaryIO], object]) -> Path:
    """Write ``data`` (bytes, or a ``write(file)`` callback) to ``path`` atomically.

    The folder is created if needed. A failure (or a kill) before the rename leaves ``path``
    as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # as open() would create it, not mkstemp's 0600
        with os.fdopen(fd, "wb") as handle:
            if callable(data):
                data(handle)
            else:
                handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)
    return path


def atomic_write_text(path: Path, text: str) -> Path:
    """``atomic_write_bytes`` of ``text`` in UTF-8."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def is_temporary(path: Path) -> bool:
    """Whether ``path`` is named like an ``atomic_write_bytes`` temporary."""
    name = Path(path).name
    return name.startswith(".") and name.endswith(TMP_SUFFIX) and name.count(".") >= 3


def clean_stale_temporaries(folder: Path) -> list[Path]:
    """Delete the temporaries a killed writer left in ``folder``; returns them.

    Only for a folder whose one writer is the caller (the holder of its ``run_lock``): a
    temporary of a live writer elsewhere would be deleted under it."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for entry in folder.iterdir():
        if entry.is_file() and is_temporary(entry):
            with contextlib.suppress(FileNotFoundError):
                entry.unlink()
            removed.append(entry)
    if removed:
        fsync_dir(folder)
    return removed


class RunLocked(ValueError):
    """The run directory is held by another live process (the message names its PID)."""


# held locks of this process: realpath -> [fd, depth], so that the command line and the
# trainer it calls can both hold the same run (flock would refuse a second descriptor)
_HELD: dict[str, list[int]] = {}


@contextlib.contextmanager
def run_lock(folder: Path) -> Iterator[Path]:
    """Hold ``folder/.lock`` exclusively for the duration; ``RunLocked`` if another process
    holds it. Re-entrant within one process. The folder is created if needed, and removed
    again if nothing but the lock was written into it (a run refused before its first file,
    e.g. a preference the environment does not take, leaves no folder behind)."""
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    key = os.path.realpath(folder)
    if key in _HELD:
        _HELD[key][1] += 1
        try:
            yield folder
        finally:
            _HELD[key][1] -= 1
        return
    lock = folder / LOCK_FILE
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise RunLocked(
                f"{folder} is being trained by another process (PID {holder}); wait for it "
                "to finish or stop it, then --resume"
            ) from None
        raise
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _HELD[key] = [fd, 1]
        yield folder
    finally:
        _HELD.pop(key, None)
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)  # no stale PID for the next reader
            if created and [p.name for p in folder.iterdir()] == [LOCK_FILE]:
                lock.unlink()  # still ours: a process opening it now gets a new file
                folder.rmdir()
        os.close(fd)  # releases the flock
