"""The one crop type (geometry/crops.py): the box files store, the view it cuts, the intrinsics it shifts."""

import numpy as np

from nightbench import facts
from nightbench.geometry.crops import Crop


def test_box_round_trip_and_the_benchmarks_crops():
    c = Crop.from_box({"x": "64", "y": 160, "width": 1152.0, "height": 640})
    assert c == facts.RNW_ROBOTCAR_CROP and c.as_dict() == {"x": 64, "y": 160, "width": 1152, "height": 640}
    assert Crop.from_box(None) is None and c.box == (64, 160, 1152, 640)
    w, h = facts.NUSCENES_IMAGE_SIZE
    assert facts.RNW_NUSCENES_CROP.fits(w, h) and not facts.RNW_NUSCENES_CROP.fits(w, 899)


def test_apply_is_the_view_of_the_box_and_intrinsics_follow_it():
    image = np.arange(6 * 8 * 3).reshape(6, 8, 3)
    c = Crop(2, 1, 4, 3)
    view = c.apply(image)
    assert view.shape == (3, 4, 3) and np.shares_memory(view, image)
    assert (view[0, 0] == image[1, 2]).all() and (view[-1, -1] == image[3, 5]).all()
    K = np.array([[100.0, 0, 4.0], [0, 100.0, 3.0], [0, 0, 1]])
    p = np.array([0.3, -0.2, 5.0])
    u, v, _ = K @ p / p[2]
    u2, v2, _ = c.intrinsics(K) @ p / p[2]
    assert (u2, v2) == (u - 2, v - 1) and K[0, 2] == 4.0  # a copy: the caller's K is unchanged
