# RNW's RobotCar-Night protocol (Wang et al., ICCV 2021), as its released evaluation script computes it.
name: rnw-robotcar
version: 1
description: >-
  RobotCar-Night as evaluated by RNW: GT centre-cropped to 1152x640 of the 1280x960 frame, prediction resized to the
  cropped GT with nearest-neighbour, valid GT in (1e-5, 40) m, per-image median scaling, then clip to [1e-5, 40],
  metrics per image, mean over images.
dataset_kind: robotcar
gt_crop: {mode: centre, width: 1152, height: 640, expect_width: 1280, expect_height: 960}
resize: {method: nearest, domain: depth}
min_depth: 1.0e-5
max_depth: 40.0
scaling: median
clip_after_scaling: true
aggregation: per_image_mean
not_comparable_with: [steps-robotcar@1, md4all-robotcar@1, md4all-robotcar-metric@1]
citation: >-
  K. Wang, Z. Zhang, Z. Yan, X. Li, B. Xu, J. Li, J. Yang. Regularizing Nighttime Weirdness: Efficient Self-supervised
  Monocular Depth Estimation in the Dark. ICCV 2021.
notes: >-
  Predictions are expected at the aspect of the cropped GT (1152x640 = 1.8, e.g. RNW's 576x320 network output on the
  cropped image). Paper Sec. 4.2: max depth 40 m on RobotCar-Night, scale s = median(D_gt) / median(D_pred).
