"""Facts of the two benchmarks' source data that several stages use (synthetic world, readers, builders, training,
reports), written once: the RobotCar sequences RNW and md4all use, the raw image sizes, and the crops each benchmark
scores and trains on (each a :class:`~nightbench.geometry.crops.Crop` in pixels of the stored image)."""

from __future__ import annotations

from nightbench.geometry.crops import Crop

# Oxford RobotCar: the two sequences both benchmarks use (RNW trains its day model on the first; md4all tests on
# both) and the size of the stereo/left images (Bumblebee XB3, 1280x960).
ROBOTCAR_DAY_SEQUENCE = "2014-12-09-13-21-02"
ROBOTCAR_NIGHT_SEQUENCE = "2014-12-16-18-44-24"
ROBOTCAR_IMAGE_SIZE = (1280, 960)  # (width, height)
# RNW's centre 1152x640 of the 1280x960 frame (its datasets/robot_car.py and evaluation/eval_robotcar.py:20).
RNW_ROBOTCAR_CROP = Crop(x=64, y=160, width=1152, height=640)
# md4all's top 1280x768 (config/eval_md4allDDa_50m_robotcar_test.yaml:20-22, config/config.py:99-100): the hood out.
MD4ALL_ROBOTCAR_CROP = Crop(x=0, y=0, width=1280, height=768)

# nuScenes CAM_FRONT images are 1600x900; RNW stores and scores the 1536x768 crop at (32, 132), md4all the full frame.
NUSCENES_IMAGE_SIZE = (1600, 900)  # (width, height)
RNW_NUSCENES_CROP = Crop(x=32, y=132, width=1536, height=768)

# Each benchmark's defaults, by dataset kind: the protocol its night test set is scored under (RNW's evaluation
# scripts, splits/protocols/) and the bundled recipe that trains on it (RNW's released configs, train/recipes/).
DEFAULT_PROTOCOL = {"robotcar": "rnw-robotcar", "nuscenes": "rnw-nuscenes"}
DEFAULT_RECIPE = {"robotcar": "rc", "nuscenes": "ns"}

# MCIE's sigma per benchmark as RNW sets it (paper Sec. 4; the released rnw_rc / rnw_ns configs).
MCIE_SIGMA = {"robotcar": 0.008, "nuscenes": 0.004}
