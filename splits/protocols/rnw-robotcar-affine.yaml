# Zero-shot variant of rnw-robotcar@1: the same frames, crop, resize, valid GT and clip, but a per-image least-squares
# scale and shift fitted on disparity (the MiDaS / Depth Anything convention) instead of median scaling, for models
# that predict relative depth or disparity. Not comparable with the median-scaled protocol.
name: rnw-robotcar-affine
version: 1
description: >-
  rnw-robotcar@1 with a per-image least-squares scale and shift on disparity (1 / depth) over the valid GT pixels instead of median scaling (zero-shot evaluation of relative-depth models), then clip.
dataset_kind: robotcar
gt_crop: {mode: centre, width: 1152, height: 640, expect_width: 1280, expect_height: 960}
resize: {method: nearest, domain: depth}
min_depth: 1.0e-5
max_depth: 40.0
scaling: affine_disparity
clip_after_scaling: true
aggregation: per_image_mean
not_comparable_with: [md4all-robotcar-metric@1, md4all-robotcar@1, rnw-robotcar@1, steps-robotcar@1]
citation: >-
  K. Wang, Z. Zhang, Z. Yan, X. Li, B. Xu, J. Li, J. Yang. Regularizing Nighttime Weirdness: Efficient Self-supervised
  Monocular Depth Estimation in the Dark. ICCV 2021.
notes: >-
  Zero-shot variant: the fit (docs/evaluation.md, "Alignment modes") gives a scale-and-shift-ambiguous model its best affine map per image, so its numbers are lower than under median scaling and are ranked on their own board. The fitted scale and shift of each image are in per_image.csv.
