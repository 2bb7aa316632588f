# The evaluation released with the STEPS follow-up on the same RobotCar-Night split: as rnw-robotcar but 60 m.
name: steps-robotcar
version: 1
description: >-
  As rnw-robotcar@1 (centre crop 1152x640, nearest-neighbour resize, per-image median scaling, clip after scaling)
  but with valid GT in (1e-5, 60) m, the cap used by the evaluation script released with STEPS.
dataset_kind: robotcar
gt_crop: {mode: centre, width: 1152, height: 640, expect_width: 1280, expect_height: 960}
resize: {method: nearest, domain: depth}
min_depth: 1.0e-5
max_depth: 60.0
scaling: median
clip_after_scaling: true
aggregation: per_image_mean
not_comparable_with: [rnw-robotcar@1, md4all-robotcar@1, md4all-robotcar-metric@1]
citation: >-
  Y. Zheng et al. STEPS: Joint Self-supervised Nighttime Image Enhancement and Depth Estimation. ICRA 2023.
notes: >-
  NOT comparable with rnw-robotcar@1: the 60 m cap admits GT points between 40 and 60 m, which changes every metric.
  Numbers published under the two protocols on the same split must not be ranked together.
