# Zero-shot variant of md4all-nuscenes@2: the same frames, crop, resize, valid GT and clip, but a per-image least-squares
# scale and shift fitted on disparity (the MiDaS / Depth Anything convention) instead of median scaling, for models
# that predict relative depth or disparity. Not comparable with the median-scaled protocol.
name: md4all-nuscenes-affine
version: 1
description: >-
  md4all-nuscenes@2 with a per-image least-squares scale and shift on disparity (1 / depth) over the valid GT pixels instead of median scaling (zero-shot evaluation of relative-depth models), then clip.
dataset_kind: nuscenes
gt_crop: null
resize: {method: bilinear_align_corners, domain: depth}
aspect_tolerance: 0.02
min_depth: 0.1
max_depth: 80.0
scaling: affine_disparity
clip_after_scaling: true
arithmetic: float32
aggregation: per_image_mean
condition_groups: [all, day, night, clear, rain, day-clear, day-rain, night-clear, night-rain]
not_comparable_with: [md4all-nuscenes-metric@1, md4all-nuscenes-metric@2, md4all-nuscenes@1, md4all-nuscenes@2, rnw-nuscenes@1, steps-nuscenes@1]
citation: >-
  S. Gasperini, N. Morbitzer, H. Jung, N. Navab, F. Tombari. Robust Monocular Depth Estimation under Challenging
  Conditions. ICCV 2023.
notes: >-
  Zero-shot variant: the fit (docs/evaluation.md, "Alignment modes") gives a scale-and-shift-ambiguous model its best affine map per image, so its numbers are lower than under median scaling and are ranked on their own board. The fitted scale and shift of each image are in per_image.csv.
