# md4all's RobotCar test evaluation, metric variant (no scaling), as its released code computes it
# (github md4all/md4all @ 1cb9300; docs/protocols.md cites the line of every rule).
name: md4all-robotcar-metric
version: 2
description: >-
  md4all's RobotCar test evaluation without scaling: GT cropped to the top 1280x768 box of 1280x960, depth resized by
  torch's align_corners bilinear in float32, valid GT in (0.1, 50) m, clamp to [0.1, 50], float32 per-pixel
  arithmetic, metrics per image, mean over the images of each condition group.
dataset_kind: robotcar
gt_crop: {mode: box, x: 0, y: 0, width: 1280, height: 768, expect_width: 1280, expect_height: 960}
resize: {method: bilinear_align_corners, domain: depth}
aspect_tolerance: 0.025
min_depth: 0.1
max_depth: 50.0
scaling: none
median: lower
clip_after_scaling: true
arithmetic: float32
aggregation: per_image_mean
condition_groups: [all, day, night, clear, rain, day-clear, day-rain, night-clear, night-rain]
not_comparable_with: [md4all-robotcar@2, md4all-robotcar@1, md4all-robotcar-metric@1, rnw-robotcar@1,
                      steps-robotcar@1, adds-robotcar@1]
citation: >-
  S. Gasperini, N. Morbitzer, H. Jung, N. Navab, F. Tombari. Robust Monocular Depth Estimation under Challenging
  Conditions. ICCV 2023.
notes: >-
  Metric variant (md4all's plain numbers; '_pp' with nightbench predict --flip-average): predictions are scored in
  metres as they are, so a scale-ambiguous model scores badly here by design. Never ranked with the median variant.
