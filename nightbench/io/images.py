"""Strict image decoding for the builders: a JPEG or PNG whose data ends early is an error naming the file, where
OpenCV alone would print libjpeg's warning and return an image with a grey lower half.

Checks before decoding (cheap, on the bytes read): a JPEG must start with SOI and carry an EOI marker after its last
start-of-scan (entropy-coded data never contains FF D9, byte stuffing turns every FF into FF 00), a PNG must start
with the PNG signature and end with its IEND chunk. A file that passes and still cannot be decoded is an error too.
Corrupt bytes in the middle of a JPEG whose end is intact are not detected here (libjpeg reports them only as a
warning on stderr, which OpenCV does not expose).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nightbench.errors import NightbenchError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"


def structure_problem(data: bytes) -> str | None:
    """Why ``data`` is not a complete JPEG or PNG file, or None when it looks complete."""
    if data.startswith(b"\xff\xd8"):
        sos = data.rfind(b"\xff\xda")
        if sos < 0:
            return "JPEG without image data (no start-of-scan marker)"
        if data.rfind(b"\xff\xd9") < sos:
            return "JPEG data ends early (no end-of-image marker after the last scan): truncated file"
        return None
    if data.startswith(PNG_SIGNATURE):
        if not data.rstrip(b"\x00").endswith(PNG_IEND):
            return "PNG data ends early (no IEND chunk at the end): truncated file"
        return None
    return "neither a JPEG nor a PNG file (unknown signature)"


def read_image_strict(path: str | Path, flags: int, missing: str = "image file is missing") -> np.ndarray:
    """Read and decode a JPEG/PNG with ``cv2.imdecode(flags)``; one-line errors for a missing, truncated or
    undecodable file (``missing`` words the first)."""
    import cv2

    try:
        data = Path(path).read_bytes()
    except (FileNotFoundError, IsADirectoryError):
        raise NightbenchError(missing, path) from None
    problem = structure_problem(data)
    if problem:
        raise NightbenchError(f"image file is damaged: {problem}", path)
    image = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if image is None:
        raise NightbenchError("image file cannot be decoded (corrupt data)", path)
    return image
