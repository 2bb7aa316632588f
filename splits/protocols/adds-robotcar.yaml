# ADDS-DepthNet's RobotCar evaluation (Liu et al., ICCV 2021; github LINA-lln/ADDS-DepthNet, evaluate_depth.py and
# datasets/kitti_dataset.py): docs/protocols.md cites the line of every rule.
name: adds-robotcar
version: 1
description: >-
  ADDS-DepthNet's RobotCar evaluation: GT rows 160..799 of 1280x960 (the centre 1280x640), the predicted disparity
  resized to it bilinearly (OpenCV, half-pixel centres) then inverted, per-image median scaling over every pixel with
  GT > 0 (no cap), clip to [1e-3, 80] m, then metrics on the pixels with 0 < GT <= 60 m (inclusive), mean over images.
dataset_kind: robotcar
gt_crop: {mode: centre, width: 1280, height: 640, expect_width: 1280, expect_height: 960}
resize: {method: bilinear, domain: disparity}
min_depth: 0.0
max_depth: 60.0
max_inclusive: true
scaling: median
median_pixels: positive_gt
clip_after_scaling: true
clip: [1.0e-3, 80.0]
aggregation: per_image_mean
not_comparable_with: [rnw-robotcar@1, steps-robotcar@1, md4all-robotcar@2, md4all-robotcar-metric@2]
citation: >-
  L. Liu, X. Song, M. Wang, Y. Liu, L. Zhang. Self-supervised Monocular Depth Estimation for All Day Images using
  Domain Separation. ICCV 2021.
notes: >-
  ADDS reads its GT from 16-bit PNGs (depth x 256, datasets/kitti_dataset.py); nightbench scores the float32 GT of the
  dataset it is given, so GT quantised to 1/256 m differs from ADDS's files by up to 2 mm per pixel.
