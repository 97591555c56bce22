"""Small helpers shared by the writers: atomic file writing and strict JSON.

Every result file fgnav writes goes through :func:`atomic_open`: the bytes go to a temporary file in the
target's folder, are flushed and fsync'ed, and only then replace the target with :func:`os.replace` (atomic
on POSIX and Windows when both paths are on one file system). A crash or an exception mid-write therefore
leaves either the old file or the complete new one, never a half file, and no temporary file behind.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", encoding: str | None = "utf-8",
                newline: str | None = None) -> Iterator[IO]:
    """Open a temporary file beside ``path`` for writing; on success it atomically becomes ``path``.

    Parameters
    ----------
    path : target file; missing parent folders are created
    mode : ``"w"`` (text) or ``"wb"`` (binary)
    encoding, newline : as for :func:`open` (text mode only)

    On an exception inside the ``with`` block the temporary file is removed, ``path`` is left as it was
    and the exception propagates.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    tmp = Path(tmp_name)
    try:
        if mode == "wb":
            f = os.fdopen(fd, "wb")
        else:
            f = os.fdopen(fd, "w", encoding=encoding, newline=newline)
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        # mkstemp creates 0600 files; results should have the usual permissions (umask applied)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    _fsync_dir(folder)


def _fsync_dir(folder: Path) -> None:
    """Make the rename durable where the platform allows opening a directory (POSIX)."""
    try:
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "w", encoding=encoding) as f:
        f.write(text)
    return Path(path)


def json_clean(obj: Any) -> Any:
    """A JSON-ready copy of ``obj``: NaN/±inf -> None, numpy scalars/arrays -> Python, tuples -> lists,
    paths -> str, mapping keys -> str."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.ndarray):
        return json_clean(obj.tolist())
    if isinstance(obj, Mapping):
        return {str(k): json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_clean(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"json_clean: cannot serialise {type(obj).__name__} {obj!r}")


def dumps_json(obj: Any, indent: int | None = 2) -> str:
    """Strict JSON text of ``obj`` (NaN and inf become ``null``; never the non-standard ``NaN`` token)."""
    return json.dumps(json_clean(obj), indent=indent, allow_nan=False) + "\n"


def write_json(path: str | Path, obj: Any, indent: int | None = 2) -> Path:
    """Write ``obj`` as strict JSON to ``path`` atomically (NaN -> null); returns the path."""
    return atomic_write_text(path, dumps_json(obj, indent))


def numba_cached(dispatcher) -> bool:
    """True when the numba function ``dispatcher`` needs no compiling: compiled in this process already, or its
    code is in numba's on-disk cache (``cache=True``: ``__pycache__`` beside its file, or numba's user-wide cache
    directory when the installed package's folder is not writable; ``NUMBA_CACHE_DIR`` overrides both). A stale
    entry (other numba or CPU) still compiles, so this is a hint for the progress display, not a guarantee."""
    if dispatcher.signatures:
        return True
    try:
        return os.path.exists(dispatcher._cache._cache_file._index_path)
    except AttributeError:  # numba's cache internals changed: assume a compile
        return False
