"""Write files so that a reader never sees a half-written one: write to a temp name, fsync, rename.

Bulk writers (the builders' frame jobs) pass ``durable=False`` and make a whole batch durable afterwards with
:func:`make_durable`: the data is the same, but the process does not wait for the disk after every file.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``, on error removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:  # name the file the caller asked for, not the temporary one
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; final files get the usual permissions
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except OSError as exc:  # disk full, read-only, ...: name the file the caller asked for
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        if exc.filename in (None, str(tmp_path)) and exc.errno is not None:
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def write_bytes(path: str | Path, data: bytes, durable: bool = True) -> None:
    """Atomically write raw bytes; ``durable``: fsync before the rename (else see :func:`make_durable`)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            if durable:
                f.flush()
                os.fsync(f.fileno())


def make_durable(paths: Iterable[str | Path]) -> None:
    """fsync files written with ``durable=False``, then their folders (so that the renames last too). Done once
    for a batch it costs little: by then the kernel has written most of the data back."""
    paths = [Path(p) for p in paths]
    for p in [*paths, *sorted({p.parent for p in paths})]:
        try:
            fd = os.open(p, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:  # e.g. disk full when the data reaches the disk: name the file
            raise OSError(exc.errno, exc.strerror, str(p)) from None


def write_text(path: str | Path, text: str, durable: bool = True) -> None:
    """Atomically write UTF-8 text."""
    write_bytes(path, text.encode("utf-8"), durable)


def write_json(path: str | Path, obj: Any, durable: bool = True) -> None:
    """Atomically write JSON with sorted keys and a trailing newline (byte-reproducible)."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n", durable)


def write_npy(path: str | Path, array: np.ndarray) -> None:
    """Atomically write one array in .npy format (no pickle)."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    write_bytes(path, buf.getvalue())


def write_image(path: str | Path, image: np.ndarray, params: list[int] | None = None) -> None:
    """Atomically write an image with OpenCV; the format follows the suffix (.png, .jpg)."""
    import cv2

    ok, encoded = cv2.imencode(Path(path).suffix, image, params or [])
    if not ok:
        raise OSError(f"{path}: OpenCV could not encode the image")
    write_bytes(path, encoded.tobytes())


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
