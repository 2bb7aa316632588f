"""Mean luminance of a test image, the quantity of the darkness breakdown, computed once: by the builders from the
bytes they write (stored in the layout's record under ``luminance``), by eval only for datasets without it.

Luminance is Rec.601 luma Y = 0.299 R + 0.587 G + 0.114 B as OpenCV decodes a file to 8-bit greyscale (a JPEG's own Y
channel; a PNG converted with those weights), averaged over the region of the image matching a GT crop box. A PNG is
lossless, so for one the builders compute the same greyscale from the array they encode (:func:`png_grey`) instead
of decoding the file again. The stored values are keyed by that box, ``"x,y,w,h"`` in GT pixels: the full GT frame,
and the dataset's train crop when it has one (the crops of the shipped protocols).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

REDUCED_FACTOR = 4  # fallback decode at 1/4 size: a JPEG decodes several times faster (DCT scaling)


def crop_key(crop: tuple[int, int, int, int]) -> str:
    return ",".join(str(int(v)) for v in crop)


def mean_luminance(grey: np.ndarray, crop: tuple[int, int, int, int], gt_shape: tuple[int, int]) -> float:
    """Mean luminance (0-255) of an 8-bit greyscale image (H, W) over the region matching the GT crop ``crop``
    (x, y, w, h in GT pixels of a ``gt_shape`` (H, W) map); the box is rescaled when the image has another size."""
    import cv2

    H, W = gt_shape
    h_img, w_img = grey.shape[:2]
    x, y, w, h = crop
    sx, sy = w_img / W, h_img / H
    region = grey[int(round(y * sy)):int(round((y + h) * sy)), int(round(x * sx)):int(round((x + w) * sx))]
    if region.size == 0:
        region = grey
    return float(cv2.mean(region)[0])


def luminance_of_encoded(data: bytes, gt_shape: tuple[int, int], crops: list[tuple[int, int, int, int]]
                         ) -> dict[str, float]:
    """What a builder stores for a test image it just encoded (a JPEG: lossy, so decoded): {crop_key: mean
    luminance} for each crop box."""
    import cv2

    return _luminance_of_grey(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE), gt_shape, crops)


# OpenCV's PNG decoder asks libpng for greyscale with png_set_rgb_to_gray(png, 1, 0.299, 0.587); libpng turns the
# weights into 15-bit fixed point (29900 * 32768 // 100000 = 9797 for red, 19234 for green, blue the rest: 3737) and
# truncates the sum. tests/test_luminance.py pins png_grey equal to cv2.imdecode(IMREAD_GRAYSCALE).
PNG_GREY_WEIGHTS_RGB = (9797, 19234, 3737)


def png_grey(rgb: np.ndarray) -> np.ndarray:
    """The 8-bit greyscale (H, W) uint8 that OpenCV's greyscale decode of this (H, W, 3) uint8 RGB image, saved as
    PNG, returns, computed from the array (about 7x faster than decoding the file)."""
    import cv2

    weighted = cv2.transform(rgb.astype(np.float32), np.array([PNG_GREY_WEIGHTS_RGB], np.float64))
    return (weighted.astype(np.int32) >> 15).astype(np.uint8)  # exact: the sums are integers below 2^24


def luminance_of_png_image(rgb: np.ndarray, gt_shape: tuple[int, int], crops: list[tuple[int, int, int, int]]
                           ) -> dict[str, float]:
    """What a builder stores for a test image it writes as PNG: {crop_key: mean luminance} for each crop box, equal
    to :func:`luminance_of_encoded` on the PNG's bytes."""
    return _luminance_of_grey(png_grey(rgb), gt_shape, crops)


def _luminance_of_grey(grey: np.ndarray, gt_shape: tuple[int, int], crops: list[tuple[int, int, int, int]]
                       ) -> dict[str, float]:
    """{crop_key: mean luminance, rounded as stored} of a greyscale (H, W) uint8 image for each crop box."""
    return {crop_key(c): round(mean_luminance(grey, c, gt_shape), 6) for c in crops}


def split_luminance(records: list[dict]) -> tuple[dict[str, dict[str, float]], list[dict]]:
    """A builder's test-frame records -> ({id: stored luminance} of the frames that wrote an image, the records
    without it, as the GT report lists them)."""
    stored = {r["id"]: r["luminance"] for r in records if "luminance" in r}
    return stored, [{k: v for k, v in r.items() if k != "luminance"} for r in records]


def luminance_of_file(path: str | Path, crop: tuple[int, int, int, int], gt_shape: tuple[int, int],
                      reduced: bool = True) -> float:
    """Eval's fallback for datasets without stored values: decode the file to greyscale (at 1/4 size when
    ``reduced``: tests check that its darkness bins match a full decode) and average over the crop."""
    return mean_luminance(decode_grey(path, reduced), crop, gt_shape)


def luminance_of_file_crops(path: str | Path, crops: list[tuple[int, int, int, int]], gt_shape: tuple[int, int]
                            ) -> dict[str, float]:
    """{crop key: :func:`luminance_of_file`} for several crops from one decode (what ``nightbench pack`` stores
    for a dataset made elsewhere: exactly the values eval's fallback would compute)."""
    grey = decode_grey(path)
    return {crop_key(c): mean_luminance(grey, c, gt_shape) for c in crops}


def decode_grey(path: str | Path, reduced: bool = True) -> np.ndarray:
    """The greyscale (h, w) uint8 image that eval's fallback averages (at 1/``REDUCED_FACTOR`` size when
    ``reduced``); one-line errors for a missing or damaged file."""
    import cv2

    from nightbench.io.images import read_image_strict

    flags = {2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4,
             8: cv2.IMREAD_REDUCED_GRAYSCALE_8}[REDUCED_FACTOR] if reduced else cv2.IMREAD_GRAYSCALE
    return read_image_strict(path, flags)
