"""Strict image decoding for the builders: a JPEG or PNG whose data ends early is an error naming the file, where
OpenCV alone would print libjpeg's warning and return an image with a grey lower half.

Checks before decoding (cheap, on the bytes read): a JPEG must start with SOI and carry an EOI marker after its last
start-of-scan (entropy-coded data never contains FF D9, byte stuffing turns every FF into FF 00), a PNG must start
with the PNG signature and end with its IEND chunk. A file that passes and still cannot be decoded is an error too.
Corrupt data inside a complete file is reported by libjpeg / libpng only as a message on stderr (OpenCV returns an
image anyway), so the decode runs with file descriptor 2 captured: a libjpeg warning or a libpng error is an error
naming the file, anything else written meanwhile is passed on to stderr. The capture is process-wide, so decodes in
threads of one process take turns (builders run one frame per process or thread).
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from nightbench.errors import NightbenchError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"
# What libjpeg (as a warning) and libpng (as an error) print for damaged data that OpenCV still decodes.
DECODER_COMPLAINTS = (b"Corrupt JPEG data", b"Premature end of JPEG file", b"Invalid JPEG file", b"Bogus ",
                      b"libpng error")
_STDERR_LOCK = threading.Lock()


def structure_problem(data: bytes) -> str | None:
    """Why ``data`` is not a complete JPEG or PNG file, or None when it looks complete."""
    if data.startswith(b"\xff\xd8"):
        if data.find(b"\xff\xda") < 0:
            return "JPEG without image data (no start-of-scan marker)"
        # the last EOI lies after the last SOS: searched from the end and forward from the EOI, so a baseline
        # JPEG's scan data (the whole file after its header) is not read backwards for its one SOS
        eoi = data.rfind(b"\xff\xd9")
        if eoi < 0 or data.find(b"\xff\xda", eoi) >= 0:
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
    with _stderr_captured() as said:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    complaint = next((line for line in bytes(said).splitlines() if line.startswith(DECODER_COMPLAINTS)), None)
    if complaint is not None:
        raise NightbenchError(f"image file is damaged: the decoder reports '{complaint.decode(errors='replace')}'",
                              path)
    if image is None:
        raise NightbenchError("image file cannot be decoded (corrupt data)", path)
    return image


@contextlib.contextmanager
def _stderr_captured() -> Iterator[bytearray]:
    """Capture what C libraries write to file descriptor 2 during the block into the yielded bytearray; output
    that is not a decoder complaint is written on to the real stderr."""
    said = bytearray()
    with _STDERR_LOCK, tempfile.TemporaryFile() as tmp:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        try:
            yield said
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            said.extend(tmp.read())
            # the rest as it was written, line endings kept (a progress bar redrawn with \r stays one line)
            rest = b"".join(ln for ln in bytes(said).splitlines(keepends=True) if not ln.startswith(DECODER_COMPLAINTS))
            if rest:
                os.write(2, rest)
