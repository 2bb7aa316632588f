"""A crop of an image: the one type for every crop the stages pass around (the benchmarks' crops in
:mod:`nightbench.facts`, a build's training crop, a checkpoint's input crop). Files store it as the box
``{"x", "y", "width", "height"}`` (:meth:`Crop.as_dict`, :meth:`Crop.from_box`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Crop:
    """Top-left corner (x, y) and size (width, height) of a box, in pixels of the image it is taken from."""

    x: int
    y: int
    width: int
    height: int

    @classmethod
    def from_box(cls, box: Mapping[str, Any] | None) -> Crop | None:
        """The crop a file's ``{x, y, width, height}`` box describes (None stays None)."""
        if box is None:
            return None
        return cls(int(box["x"]), int(box["y"]), int(box["width"]), int(box["height"]))

    def as_dict(self) -> dict[str, int]:
        """The box as files store it."""
        return {"x": self.x, "y": self.y, "width": self.width, "height": self.height}

    @property
    def box(self) -> tuple[int, int, int, int]:
        """(x, y, width, height)."""
        return self.x, self.y, self.width, self.height

    def fits(self, width: int, height: int) -> bool:
        """Whether the crop lies inside an image of ``width`` x ``height``."""
        return self.x + self.width <= width and self.y + self.height <= height

    def apply(self, image: np.ndarray) -> np.ndarray:
        """The cropped view of an image (H, W, ...) (no copy)."""
        return image[self.y:self.y + self.height, self.x:self.x + self.width]

    def intrinsics(self, K: np.ndarray) -> np.ndarray:
        """3x3 intrinsics (float64 copy) of the cropped image: the principal point moves by the crop's corner."""
        K2 = np.array(K, dtype=np.float64, copy=True)
        K2[0, 2] -= self.x
        K2[1, 2] -= self.y
        return K2
