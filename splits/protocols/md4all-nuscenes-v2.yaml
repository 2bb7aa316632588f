# md4all's nuScenes val evaluation (Gasperini et al., ICCV 2023) as its released code computes it
# (github md4all/md4all @ 1cb9300): utils/depth.py compute_depth_metrics, evaluation/evaluator.py, config/config.py.
name: md4all-nuscenes
version: 2
description: >-
  md4all's nuScenes val evaluation: GT at the full 1600x900 (no crop), the predicted depth resized to it by torch's
  bilinear interpolation with align_corners=True in float32, valid GT in (0.1, 80) m, per-image median scaling with
  torch's median (the lower middle value), clamp to [0.1, 80], float32 per-pixel arithmetic, metrics per image, mean
  over the images of each condition group.
dataset_kind: nuscenes
gt_crop: null
resize: {method: bilinear_align_corners, domain: depth}
# md4all's own network output is 576x320 (aspect 1.800), 1.25 % off the GT's 1.778.
aspect_tolerance: 0.02
min_depth: 0.1
max_depth: 80.0
scaling: median
median: lower
clip_after_scaling: true
arithmetic: float32
aggregation: per_image_mean
condition_groups: [all, day, night, clear, rain, day-clear, day-rain, night-clear, night-rain]
not_comparable_with: [md4all-nuscenes-metric@2, md4all-nuscenes@1, md4all-nuscenes-metric@1, rnw-nuscenes@1,
                      steps-nuscenes@1]
citation: >-
  S. Gasperini, N. Morbitzer, H. Jung, N. Navab, F. Tombari. Robust Monocular Depth Estimation under Challenging
  Conditions. ICCV 2023.
notes: >-
  Median-scaled variant (md4all's '_gt' numbers; '_pp_gt' with nightbench predict --flip-average). Frames: every
  CAM_FRONT key frame of the devkit's val scenes (nightbench build nuscenes --preset ns-md4all).
