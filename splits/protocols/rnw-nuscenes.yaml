# RNW's nuScenes-Night protocol (Wang et al., ICCV 2021).
name: rnw-nuscenes
version: 1
description: >-
  nuScenes-Night as evaluated by RNW: no GT crop (images and GT are already 1536x768), prediction resized to the GT
  with nearest-neighbour, valid GT in (1e-5, 60) m, per-image median scaling, then clip to [1e-5, 60], metrics per
  image, mean over images.
dataset_kind: nuscenes
gt_crop: null
resize: {method: nearest, domain: depth}
min_depth: 1.0e-5
max_depth: 60.0
scaling: median
clip_after_scaling: true
aggregation: per_image_mean
not_comparable_with: [md4all-nuscenes@1, md4all-nuscenes-metric@1]
citation: >-
  K. Wang, Z. Zhang, Z. Yan, X. Li, B. Xu, J. Li, J. Yang. Regularizing Nighttime Weirdness: Efficient Self-supervised
  Monocular Depth Estimation in the Dark. ICCV 2021.
notes: >-
  Paper Sec. 4.2: max depth 60 m on nuScenes-Night. Predictions are expected at the GT's aspect (1536x768 = 2.0, e.g.
  RNW's 768x384 network output).
