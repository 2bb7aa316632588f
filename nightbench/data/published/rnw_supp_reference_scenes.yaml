# Numbers published in the RNW supplementary material, "Selection of Referenced Scene" (\label{tab.compare_scenes}):
# nuScenes-Night results with PBR reference depth maps from nuScenes-Day or RobotCar-Day. Typed from
# ../shared/reference/rnw_paper.tex; obtained by the paper's authors on the real nuScenes-Night test set.
table: Supp. reference scenes
table_label: tab.compare_scenes
order: 3
digits: 4
citation: &rnw "Wang, Zhang, Yan, Li, Xu, Li, Yang. Regularizing Nighttime Weirdness: Efficient Self-supervised Monocular Depth Estimation in the Dark. ICCV 2021"
rows:
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: MonoDepth2, label: MonoDepth2, source: published, citation: *rnw, table: Supp. reference scenes,
     metrics: {abs_rel: 1.1848, sq_rel: 42.3059, rmse: 21.6129, rmse_log: 1.5699, a1: 0.1842, a2: 0.3598, a3: 0.5044}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: SfMLearner, label: SfMLearner, source: published, citation: *rnw, table: Supp. reference scenes,
     metrics: {abs_rel: 0.6004, sq_rel: 8.6346, rmse: 15.4351, rmse_log: 0.7522, a1: 0.2145, a2: 0.4166, a3: 0.5961}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: SC-SfMLearner, label: SC-SfMLearner, source: published, citation: *rnw, table: Supp. reference scenes,
     metrics: {abs_rel: 1.0508, sq_rel: 30.5865, rmse: 19.6004, rmse_log: 0.8854, a1: 0.1823, a2: 0.3673, a3: 0.5422}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: PackNet, label: PackNet, source: published, citation: *rnw, table: Supp. reference scenes,
     metrics: {abs_rel: 1.5675, sq_rel: 61.5101, rmse: 25.8318, rmse_log: 1.3717, a1: 0.1387, a2: 0.2980, a3: 0.4313}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: FM, label: FM, source: published, citation: *rnw, table: Supp. reference scenes,
     metrics: {abs_rel: 1.1383, sq_rel: 41.6166, rmse: 20.8481, rmse_log: 1.1483, a1: 0.2376, a2: 0.4252, a3: 0.5650}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: RNW (nuScenes-Day reference), label: Our (nuScenes-Day), source: published, citation: *rnw, table: Supp. reference scenes,
     metrics: {abs_rel: 0.3150, sq_rel: 3.7926, rmse: 9.6408, rmse_log: 0.4026, a1: 0.5081, a2: 0.7776, a3: 0.8959}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: RNW (RobotCar-Day reference), label: Our (RobotCar-Day), source: published, citation: *rnw, table: Supp. reference scenes,
     metrics: {abs_rel: 0.3285, sq_rel: 4.3069, rmse: 10.2651, rmse_log: 0.4197, a1: 0.5142, a2: 0.7642, a3: 0.8813}}
