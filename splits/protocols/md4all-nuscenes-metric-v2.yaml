# md4all's nuScenes val evaluation, metric variant (no scaling), as its released code computes it
# (github md4all/md4all @ 1cb9300; docs/protocols.md cites the line of every rule).
name: md4all-nuscenes-metric
version: 2
description: >-
  md4all's nuScenes val evaluation without scaling: GT at the full 1600x900, depth resized by torch's align_corners
  bilinear in float32, valid GT in (0.1, 80) m, clamp to [0.1, 80], float32 per-pixel arithmetic, metrics per image,
  mean over the images of each condition group.
dataset_kind: nuscenes
gt_crop: null
resize: {method: bilinear_align_corners, domain: depth}
aspect_tolerance: 0.02
min_depth: 0.1
max_depth: 80.0
scaling: none
median: lower
clip_after_scaling: true
arithmetic: float32
aggregation: per_image_mean
condition_groups: [all, day, night, clear, rain, day-clear, day-rain, night-clear, night-rain]
not_comparable_with: [md4all-nuscenes@2, md4all-nuscenes@1, md4all-nuscenes-metric@1, rnw-nuscenes@1,
                      steps-nuscenes@1]
citation: >-
  S. Gasperini, N. Morbitzer, H. Jung, N. Navab, F. Tombari. Robust Monocular Depth Estimation under Challenging
  Conditions. ICCV 2023.
notes: >-
  Metric variant (md4all's plain numbers; '_pp' with nightbench predict --flip-average): predictions are scored in
  metres as they are. Never ranked with the median variant.
