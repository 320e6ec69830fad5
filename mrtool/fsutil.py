"""Small file-system helpers shared by the pipeline's cache, its stat cache and depfiles:
atomic text writes and copies (temp file + rename in the target's folder: a reader sees the old
file or the new one, never half of one) and advisory file locks.

Image files are written by ``mrtool.io.atomic_output``; these are for the pipeline's own small
text files and for copying finished products out of the cache.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile

from mrtool.errors import OutputError


def atomic_write_text(path: str, text: str) -> None:
    """Write a small text file by temp + rename in its folder (0644 under the usual umask)."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, file_mode())   # mkstemp makes 0600 files, kept after the rename
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_copy(src: str, dst: str) -> None:
    """Copy `src` to `dst` by temp + rename beside `dst`: `dst` is the old file or the new one.
    The temporary file is named like mrtool.io's, so a later copy removes what a killed one left."""
    from mrtool.io import remove_stale_temps, temp_prefix

    folder = os.path.dirname(os.path.abspath(dst))
    prefix, suffix = temp_prefix(dst)
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
    except OSError as exc:
        raise OutputError(f"output {dst}: cannot write in {folder} ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as out, open(src, "rb") as inp:
            shutil.copyfileobj(inp, out, 1 << 20)
        os.chmod(tmp, file_mode())
        os.replace(tmp, dst)
        remove_stale_temps(dst)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise OutputError(f"output {dst}: cannot write it ({exc.strerror})") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def file_mode() -> int:
    """The mode a new file gets under the current umask (0644 under the usual 022)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def file_lock(path: str, shared: bool = False):
    """An advisory lock (flock) held for the `with` block; released if we die. Exclusive, or
    `shared` (any number of shared holders, no exclusive one)."""
    try:
        import fcntl
    except ImportError:   # pragma: no cover - not Unix: atomic renames still keep entries whole
        yield
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)       # closing releases the lock
