# Numbers published in the RNW paper, Table 1 ("Quantitative results", \label{tab.compare}), typed from
# ../shared/reference/rnw_paper.tex. Metrics are as printed (delta thresholds as fractions). The paper's
# evaluation: RobotCar-Night GT capped at 40 m, nuScenes-Night at 60 m, per-image median scaling.
# These rows were obtained by the paper's authors on the real RobotCar-Night / nuScenes-Night test sets;
# nightbench does not recompute them. tests/test_leaderboard_published.py checks every number against the .tex.
# order: the table's position among the paper's tables; digits: the decimals the paper prints (used for display).
table: Table 1
table_label: tab.compare
order: 1
digits: 4
citation: &rnw "Wang, Zhang, Yan, Li, Xu, Li, Yang. Regularizing Nighttime Weirdness: Efficient Self-supervised Monocular Depth Estimation in the Dark. ICCV 2021"
rows:
  # --- RobotCar-Night -----------------------------------------------------------------------------
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: MonoDepth2, label: MonoDepth2, source: published, citation: *rnw, table: Table 1, note: "baseline (underlined in the paper)",
     metrics: {abs_rel: 0.3999, sq_rel: 7.4511, rmse: 6.6416, rmse_log: 0.4429, a1: 0.7444, a2: 0.8921, a3: 0.9280}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: SfMLearner, label: SfMLearner, source: published, citation: *rnw, table: Table 1,
     metrics: {abs_rel: 0.6754, sq_rel: 15.4334, rmse: 9.4324, rmse_log: 0.6046, a1: 0.5465, a2: 0.8003, a3: 0.8733}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: SC-SfMLearner, label: SC-SfMLearner, source: published, citation: *rnw, table: Table 1,
     metrics: {abs_rel: 0.6029, sq_rel: 16.0173, rmse: 9.2453, rmse_log: 0.5620, a1: 0.7185, a2: 0.8722, a3: 0.9091}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: PackNet, label: PackNet, source: published, citation: *rnw, table: Table 1,
     metrics: {abs_rel: 0.2836, sq_rel: 4.0257, rmse: 5.3864, rmse_log: 0.3351, a1: 0.7425, a2: 0.9143, a3: 0.9560}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: FM, label: FM, source: published, citation: *rnw, table: Table 1,
     metrics: {abs_rel: 0.3953, sq_rel: 7.5579, rmse: 6.7002, rmse_log: 0.4391, a1: 0.7605, a2: 0.8943, a3: 0.9299}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: DeFeat-Net, label: DeFeat-Net, source: published, citation: *rnw, table: Table 1,
     note: "tested with a checkpoint trained on RobotCar-Season",
     metrics: {abs_rel: 0.3929, sq_rel: 4.8955, rmse: 6.3429, rmse_log: 0.4236, a1: 0.6256, a2: 0.8290, a3: 0.8992}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: MonoDepth2 (Day), label: MonoDepth2 (Day), source: published, citation: *rnw, table: Table 1,
     note: "trained on a daytime dataset",
     metrics: {abs_rel: 0.3211, sq_rel: 1.8672, rmse: 4.9818, rmse_log: 0.3568, a1: 0.4446, a2: 0.7813, a3: 0.9353}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: FM (Day), label: FM (Day), source: published, citation: *rnw, table: Table 1,
     note: "trained on a daytime dataset",
     metrics: {abs_rel: 0.2928, sq_rel: 1.5380, rmse: 4.5951, rmse_log: 0.3337, a1: 0.4888, a2: 0.8054, a3: 0.9497}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: Reg Only, label: Reg Only, source: published, citation: *rnw, table: Table 1,
     note: "PBR regularization as the only loss",
     metrics: {abs_rel: 0.5006, sq_rel: 3.7608, rmse: 6.6351, rmse_log: 0.7518, a1: 0.2841, a2: 0.5643, a3: 0.8156}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: RNW, label: Our, source: published, citation: *rnw, table: Table 1,
     metrics: {abs_rel: 0.1205, sq_rel: 0.5204, rmse: 2.9015, rmse_log: 0.1633, a1: 0.8794, a2: 0.9688, a3: 0.9896}}
  # --- nuScenes-Night -----------------------------------------------------------------------------
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: MonoDepth2, label: MonoDepth2, source: published, citation: *rnw, table: Table 1, note: "baseline (underlined in the paper)",
     metrics: {abs_rel: 1.1848, sq_rel: 42.3059, rmse: 21.6129, rmse_log: 1.5699, a1: 0.1842, a2: 0.3598, a3: 0.5044}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: SfMLearner, label: SfMLearner, source: published, citation: *rnw, table: Table 1,
     metrics: {abs_rel: 0.6004, sq_rel: 8.6346, rmse: 15.4351, rmse_log: 0.7522, a1: 0.2145, a2: 0.4166, a3: 0.5961}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: SC-SfMLearner, label: SC-SfMLearner, source: published, citation: *rnw, table: Table 1,
     metrics: {abs_rel: 1.0508, sq_rel: 30.5865, rmse: 19.6004, rmse_log: 0.8854, a1: 0.1823, a2: 0.3673, a3: 0.5422}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: PackNet, label: PackNet, source: published, citation: *rnw, table: Table 1,
     metrics: {abs_rel: 1.5675, sq_rel: 61.5101, rmse: 25.8318, rmse_log: 1.3717, a1: 0.1387, a2: 0.2980, a3: 0.4313}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: FM, label: FM, source: published, citation: *rnw, table: Table 1,
     metrics: {abs_rel: 1.1383, sq_rel: 41.6166, rmse: 20.8481, rmse_log: 1.1483, a1: 0.2376, a2: 0.4252, a3: 0.5650}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: RNW, label: Our, source: published, citation: *rnw, table: Table 1,
     metrics: {abs_rel: 0.3150, sq_rel: 3.7926, rmse: 9.6408, rmse_log: 0.4026, a1: 0.5081, a2: 0.7776, a3: 0.8959}}
