"""How RNW's released code reads a dataset (github w2kun/RNW at e464cb7), re-stated for tests: the file names, list
syntax, image reads and intrinsics of ``datasets/robot_car.py`` (``read_chunks``, ``load_intrinsic``,
``__getitem__``), ``datasets/nuscenes.py`` (``read_chunks``, ``__getitem__``) and the test scripts
``test_robotcar_disp.py`` / ``test_nuscenes_disp.py`` (test order = line order of the split file).

``utils.read_list_from_file`` is not in the snapshot that could be read; the published split files fix its
behaviour: RobotCar's ``train_split.txt`` has a ``#`` header and ``<timestamp> <chunk>`` lines that the loader joins
to ``rgb/`` and reads as ``<item>.png``, and nuScenes' scene lists have no header, so it skips ``#`` lines and keeps
the first whitespace field of each line.
"""

from __future__ import annotations

import os

import cv2
import numpy as np


def read_list_from_file(path: str, fields: int) -> list[str]:
    out = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if line and not line.startswith("#"):
                out.append(" ".join(line.split()[:fields]))
    return out


def robotcar_train_items(root: str) -> tuple[list[list[str]], np.ndarray]:
    """``RobotCarSequence``: chunks of image paths (without ``.png``) and the 4x4 intrinsic it builds."""
    chunks, chunk = [], []
    for item in read_list_from_file(os.path.join(root, "train_split.txt"), 1):
        if item.startswith("-----"):
            chunks.append(chunk[:])
            chunk.clear()
        else:
            chunk.append(os.path.join(root, "rgb/", item))
    if chunk:
        chunks.append(chunk)
    k = np.load(os.path.join(root, "intrinsic.npy")).astype(np.float32)
    K = np.array([[k[0, 0], 0, k[0, 2], 0], [0, k[1, 1], k[1, 2], 0], [0, 0, 1, 0], [0, 0, 0, 1]], np.float32)
    return chunks, K


def robotcar_read(item: str) -> np.ndarray:
    image = cv2.imread(item + ".png")
    assert image is not None, f"{item} reads None."
    return image


def robotcar_test_items(root: str) -> list[str]:
    """``test_robotcar_disp.py``: prediction row i belongs to line i; images ``rgb/<item>.png``."""
    return read_list_from_file(os.path.join(root, "test_split.txt"), 1)


def nuscenes_train_chunks(root: str, weather: str) -> list[dict]:
    """``nuScenesSequence.read_chunks`` with ``NUSCENES_ROOT['sequence'] = root/sequences``, ``['split'] =
    root/splits``: per training scene its sorted colour files and its ``intrinsic.npy``."""
    result = []
    for scene in read_list_from_file(os.path.join(root, "splits", f"{weather}_train_split.txt"), 1):
        scene_path = os.path.join(root, "sequences", scene)
        colors = sorted(read_list_from_file(os.path.join(scene_path, "file_list.txt"), 1))
        result.append({"colors": [os.path.join(root, "sequences", scene, c) for c in colors],
                       "k": np.load(os.path.join(scene_path, "intrinsic.npy"))})
    return result


def nuscenes_test_items(root: str, weather: str) -> list[str]:
    """``test_nuscenes_disp.py``: ``test/color/<item>.jpg`` in the split file's order."""
    return read_list_from_file(os.path.join(root, "splits", f"{weather}_test_split.txt"), 1)
