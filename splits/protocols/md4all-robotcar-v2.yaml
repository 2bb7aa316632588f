# md4all's RobotCar test evaluation (Gasperini et al., ICCV 2023) as its released code computes it
# (github md4all/md4all @ 1cb9300): utils/depth.py compute_depth_metrics, evaluation/evaluator.py,
# config/eval_md4allDDa_50m_robotcar_test.yaml. docs/protocols.md cites the line of every rule.
name: md4all-robotcar
version: 2
description: >-
  md4all's RobotCar test evaluation: GT 1280x960 cropped to the top 1280x768 box (the car hood dropped), the predicted
  depth resized to the crop by torch's bilinear interpolation with align_corners=True in float32, valid GT in
  (0.1, 50) m, per-image median scaling with torch's median (the lower middle value), clamp to [0.1, 50], float32
  per-pixel arithmetic, metrics per image, mean over the images of each condition group.
dataset_kind: robotcar
gt_crop: {mode: box, x: 0, y: 0, width: 1280, height: 768, expect_width: 1280, expect_height: 960}
resize: {method: bilinear_align_corners, domain: depth}
# md4all's own network output is 544x320 (aspect 1.700), 2.0 % off the crop's 1.667.
aspect_tolerance: 0.025
min_depth: 0.1
max_depth: 50.0
scaling: median
median: lower
clip_after_scaling: true
arithmetic: float32
aggregation: per_image_mean
condition_groups: [all, day, night, clear, rain, day-clear, day-rain, night-clear, night-rain]
not_comparable_with: [md4all-robotcar-metric@2, md4all-robotcar@1, md4all-robotcar-metric@1, rnw-robotcar@1,
                      steps-robotcar@1, adds-robotcar@1]
citation: >-
  S. Gasperini, N. Morbitzer, H. Jung, N. Navab, F. Tombari. Robust Monocular Depth Estimation under Challenging
  Conditions. ICCV 2023.
notes: >-
  Median-scaled variant (md4all's '_gt' numbers); predictions flip-averaged with nightbench predict --flip-average
  give its '_pp_gt' numbers. Test frames: md4all's split files (nightbench build robotcar --preset rc-md4all
  --md4all-splits DIR); a dataset built without them is not md4all's frame list and says so.
