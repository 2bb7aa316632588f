# The nuScenes-Night evaluation released with STEPS (github ucaszyp/STEPS, evaluation/eval_nuscenes.py): RNW's rules,
# but the test list is sorted before predicting (test_nuscenes_disp.py:45) and before reading GT (eval_nuscenes.py:105).
name: steps-nuscenes
version: 1
description: >-
  As rnw-nuscenes@1 (no crop, nearest-neighbour resize, valid GT in (1e-5, 60) m, per-image median scaling, clip after
  scaling), with STEPS's prediction order: the rows of predictions.npy follow the sorted test ids, not the split file.
dataset_kind: nuscenes
gt_crop: null
resize: {method: nearest, domain: depth}
min_depth: 1.0e-5
max_depth: 60.0
scaling: median
clip_after_scaling: true
pred_order: sorted
aggregation: per_image_mean
not_comparable_with: [md4all-nuscenes@1, md4all-nuscenes-metric@1, md4all-nuscenes@2, md4all-nuscenes-metric@2]
citation: >-
  Y. Zheng et al. STEPS: Joint Self-supervised Nighttime Image Enhancement and Depth Estimation. ICRA 2023.
notes: >-
  The numbers are those of rnw-nuscenes@1 on the same frames when the rows are paired right; the protocol exists so
  that STEPS's sorted predictions.npy is paired by id (an ids file beside the array, predictions.ids.txt, wins).
  STEPS's README reports nuScenes-Night with and without denoised (AP-BSN) inputs: denoising changes the test images,
  a dataset fact, not a protocol rule.
