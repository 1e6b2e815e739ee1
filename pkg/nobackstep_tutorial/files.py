"""Files read and written safely: bounded reads of regular files, atomic writes, a save lock.

* :func:`read_bounded` opens a file without blocking (a FIFO never hangs), refuses anything
  that is not a regular file (a device such as ``/dev/zero``, a FIFO, a folder) and a file
  larger than a bound, both before reading a byte, and reads at most the bound.
* :func:`write_atomically` writes several files as one unit: every file goes to a temporary
  file in the target folder first (flushed to disk), and only when all are written are they
  moved into place with ``os.replace``, in the order given (the last one is the file that
  binds the others, e.g. a metadata file holding their checksums). A failure before that
  point (an exception, an interrupt) leaves the old files untouched.
* :func:`folder_lock` serializes writers of one folder entry across threads and processes
  (an advisory ``fcntl`` lock on a ``.lock`` file beside it); readers take it shared where
  the lock file exists.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

try:  # POSIX; elsewhere only the in-process lock applies
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

_THREAD_LOCKS: dict[str, threading.RLock] = {}
_THREAD_LOCKS_GUARD = threading.Lock()


def _thread_lock(key: str) -> threading.RLock:
    with _THREAD_LOCKS_GUARD:
        return _THREAD_LOCKS.setdefault(key, threading.RLock())


def read_bounded(path: Path | str, limit: int, what: str = "file") -> bytes:
    """The bytes of the regular file ``path``, refused when larger than ``limit`` bytes.

    Parameters
    ----------
    path : Path or str
        The file (a symbolic link to a regular file is followed).
    limit : int
        Largest size accepted, in bytes.
    what : str
        How the message names the file.

    Raises
    ------
    ValueError
        If the file is missing, is not a regular file (FIFO, device, folder, socket), or is
        larger than ``limit`` (checked before reading, and again while reading).
    """
    path = Path(path)
    try:
        descriptor = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as error:
        raise ValueError(f"cannot open {what} {path}: {error.strerror}") from error
    with os.fdopen(descriptor, "rb") as handle:
        info = os.fstat(descriptor)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(
                f"{what} {path} is not a regular file (a FIFO, device or folder); refused "
                "before reading"
            )
        if info.st_size > limit:
            raise ValueError(
                f"{what} {path} has {info.st_size:,} bytes, more than the {limit:,} accepted; "
                "refused before reading"
            )
        data = handle.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f"{what} {path} grew beyond {limit:,} bytes while being read")
    return data


@contextlib.contextmanager
def folder_lock(path: Path | str, shared: bool = False) -> Iterator[None]:
    """Hold the lock of ``path`` (the file ``path.lock`` beside it) for a ``with`` block.

    Writers (``shared=False``) create the lock file and hold it exclusively; readers
    (``shared=True``) hold it shared, and only where it exists (a read-only folder of shipped
    files has none, and needs none). Threads of one process are serialized as well.
    """
    path = Path(path)
    lock_path = path.with_name(path.name + ".lock")
    thread_lock = _thread_lock(str(lock_path.absolute()))
    with thread_lock:
        if fcntl is None:
            yield
            return
        if shared:
            try:
                descriptor = os.open(lock_path, os.O_RDONLY)
            except OSError:
                yield
                return
        else:
            descriptor = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(descriptor, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
            yield
        finally:
            os.close(descriptor)  # releases the lock


def write_atomically(files: list[tuple[Path, bytes]]) -> None:
    """Write ``(path, content)`` pairs as one unit: temporaries first, then ``os.replace``.

    Every content is written to a temporary file in its target's folder and flushed to disk;
    only then are the temporaries moved into place, in the order given. An exception before
    the moves removes the temporaries and leaves every target as it was.
    """
    temporaries: list[tuple[Path, Path]] = []
    try:
        for path, content in files:
            descriptor, name = tempfile.mkstemp(
                prefix=f".{path.name}.", suffix=".tmp", dir=path.parent
            )
            temporaries.append((Path(name), path))
            with os.fdopen(descriptor, "wb") as handle:
                handle.write(content)
                handle.flush()
                os.fsync(handle.fileno())
            os.chmod(name, 0o644)
        for temporary, path in temporaries:
            os.replace(temporary, path)
    finally:
        for temporary, _ in temporaries:
            with contextlib.suppress(FileNotFoundError):
                temporary.unlink()
    with contextlib.suppress(OSError):  # make the renames durable where the OS allows it
        directory = os.open(files[-1][0].parent, os.O_RDONLY)
        try:
            os.fsync(directory)
        finally:
            os.close(directory)


def check_output_folder(folder: Path | str, what: str = "data_dir") -> Path:
    """Make sure ``folder`` is (or can become) a writable folder, before any work is done.

    Creates it (with its parents) when missing and writes and removes a probe file in it.

    Raises
    ------
    ValueError
        Naming ``what``, if ``folder`` is a file, cannot be created, or is not writable.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{what} {folder} is not a folder (it is a file)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        descriptor, name = tempfile.mkstemp(prefix=".write-probe.", dir=folder)
        os.close(descriptor)
        os.unlink(name)
    except OSError as error:
        raise ValueError(f"{what} {folder} cannot be written: {error.strerror or error}") from error
    return folder
