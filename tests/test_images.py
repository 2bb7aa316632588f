"""Strict image decoding (nightbench.io.images): truncated and corrupt JPEG/PNG files are one-line errors naming the
file, where OpenCV alone returns a partly grey image and prints a warning."""

import os

import cv2
import numpy as np
import pytest

from nightbench.errors import NightbenchError
from nightbench.io.images import _stderr_captured, read_image_strict


@pytest.fixture(scope="module")
def jpeg():
    image = (np.random.default_rng(0).random((96, 160, 3)) * 255).astype(np.uint8)
    return cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()


def test_intact_files_decode_as_opencv_decodes_them(jpeg, tmp_path):
    (tmp_path / "a.jpg").write_bytes(jpeg)
    np.testing.assert_array_equal(read_image_strict(tmp_path / "a.jpg", cv2.IMREAD_COLOR),
                                  cv2.imread(str(tmp_path / "a.jpg"), cv2.IMREAD_COLOR))


@pytest.mark.parametrize("damage,message", [
    (lambda b: b[: len(b) // 2], "JPEG data ends early"),
    (lambda b: b[: len(b) // 2] + b"\x55" * 200 + b[len(b) // 2 + 200:], "the decoder reports 'Corrupt JPEG data"),
    (lambda b: b"GIF89a" + b[6:], "neither a JPEG nor a PNG"),
])
def test_damaged_jpeg_is_an_error(jpeg, tmp_path, damage, message):
    path = tmp_path / "d.jpg"
    path.write_bytes(damage(jpeg))
    assert cv2.imread(str(path)) is not None or message.startswith("neither")  # OpenCV alone would accept most
    with pytest.raises(NightbenchError, match=message) as e:
        read_image_strict(path, cv2.IMREAD_COLOR)
    assert str(e.value).startswith(f"{path}: ") and "\n" not in str(e.value)


def test_missing_file_and_other_stderr_output_passes_through(tmp_path, capfd):
    with pytest.raises(NightbenchError, match="image file is missing"):
        read_image_strict(tmp_path / "none.png", cv2.IMREAD_COLOR)
    with _stderr_captured() as said:
        os.write(2, b"a message from another library\n")
    assert bytes(said) == b"a message from another library\n"
    assert "a message from another library" in capfd.readouterr().err
    with _stderr_captured():  # a progress bar redrawn meanwhile comes out as written, complaints left out
        os.write(2, b"\reval  10%\rCorrupt JPEG data: 3 extraneous bytes\n\reval  20%")
    assert capfd.readouterr().err == "\reval  10%\r\reval  20%"
