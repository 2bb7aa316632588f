"""Read array files given by users or written by nightbench with one-line errors: the bytes of a GT file, and a
``.npy`` file's array viewed from its bytes without a copy (eval reads every GT map once: it hashes and decodes the
same bytes)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from nightbench.errors import NightbenchError


def read_gt_bytes(path: Path) -> bytes:
    """The bytes of a GT file (read once: eval decodes and hashes the same bytes); one-line errors when missing or
    unreadable."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise NightbenchError("ground-truth file is missing", path) from None
    except OSError as exc:
        raise NightbenchError(f"cannot read ground-truth file ({exc.strerror})", path) from None


def npy_view(data: bytes, path: Path) -> np.ndarray:
    """The array of ``.npy`` file bytes as a read-only view of them (no copy: eval reads every GT map once); one-
    line errors for a malformed or truncated file and for object arrays (never unpickled)."""
    fmt = np.lib.format
    try:
        fp = io.BytesIO(data)
        version = fmt.read_magic(fp)
        shape, fortran, dtype = (fmt.read_array_header_1_0(fp) if version == (1, 0)
                                 else fmt.read_array_header_2_0(fp))
        if dtype.hasobject:
            raise ValueError("object arrays are not read (they would need unpickling)")
        count = int(np.prod(shape, dtype=np.int64))
        arr = np.frombuffer(data, dtype=dtype, count=count, offset=fp.tell())
    except Exception as exc:
        raise NightbenchError(f"cannot read depth map ({type(exc).__name__}: {exc})", path) from None
    return arr.reshape(shape, order="F" if fortran else "C")
