# nightbench 0.1's md4all-style protocol, superseded by md4all-robotcar@2 (md4all's released evaluation); kept so that results under it stay readable.
name: md4all-robotcar
version: 1
superseded_by: md4all-robotcar@2
description: >-
  md4all-style evaluation on robotcar: valid GT in (0.1, 50) m, prediction upsampled bilinearly (on depth) to the GT,
  per-image median scaling, then clip to [0.1, 50], metrics per image, mean over images.
dataset_kind: robotcar
gt_crop: {mode: centre, width: 1152, height: 640, expect_width: 1280, expect_height: 960}
resize: {method: bilinear, domain: depth}
min_depth: 0.1
max_depth: 50.0
scaling: median
clip_after_scaling: true
aggregation: per_image_mean
not_comparable_with: [rnw-robotcar@1, steps-robotcar@1, md4all-robotcar-metric@1]
citation: >-
  S. Gasperini, N. Morbitzer, H. Jung, N. Navab, F. Tombari. Robust Monocular Depth Estimation under Challenging
  Conditions. ICCV 2023.
notes: >-
  NOT md4all's setup: this version borrows only md4all's depth range and scores RNW's frames with RNW's crop and
  OpenCV's half-pixel bilinear resize, so its numbers compare with no published md4all number; use md4all-robotcar@2.
  Different depth range (0.1 to 50 m) and interpolation from the RNW protocols, so numbers are not comparable
  with them.
  nightbench applies the RNW test-set crop (1152x640 centre of 1280x960) so the same predictions can be scored
  under both families; check md4all's own release for its exact crop before comparing with its published numbers.
