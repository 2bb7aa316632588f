# Numbers published in the RNW paper, the ablation table (\label{tab.ablation}), typed from
# ../shared/reference/rnw_paper.tex (three decimals, as printed). Obtained by the paper's authors on the real
# RobotCar-Night / nuScenes-Night test sets. PBR = priors-based regularization, MCIE = mapping-consistent image
# enhancement, SBM = statistics-based mask, I_p = the coordinates image of PBR.
table: Ablation
table_label: tab.ablation
order: 2
digits: 3
citation: &rnw "Wang, Zhang, Yan, Li, Xu, Li, Yang. Regularizing Nighttime Weirdness: Efficient Self-supervised Monocular Depth Estimation in the Dark. ICCV 2021"
rows:
  # --- RobotCar-Night -----------------------------------------------------------------------------
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: MonoDepth2, label: MonoDepth2, source: published, citation: *rnw, table: Ablation, note: "baseline",
     metrics: {abs_rel: 0.400, sq_rel: 7.451, rmse: 6.642, rmse_log: 0.443, a1: 0.744, a2: 0.892, a3: 0.928}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: "RNW: PBR only", label: PBR Only, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 0.126, sq_rel: 0.539, rmse: 2.953, rmse_log: 0.168, a1: 0.865, a2: 0.970, a3: 0.990}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: "RNW: MCIE only", label: MCIE Only, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 0.377, sq_rel: 6.735, rmse: 6.530, rmse_log: 0.425, a1: 0.728, a2: 0.884, a3: 0.931}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: "RNW: SBM only", label: SBM Only, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 0.348, sq_rel: 5.389, rmse: 5.896, rmse_log: 0.400, a1: 0.742, a2: 0.898, a3: 0.935}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: "RNW: PBR + MCIE", label: PBR + MCIE, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 0.122, sq_rel: 0.528, rmse: 2.914, rmse_log: 0.165, a1: 0.875, a2: 0.969, a3: 0.989}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: "RNW: full without I_p", label: Full without I_p, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 0.128, sq_rel: 0.588, rmse: 3.112, rmse_log: 0.173, a1: 0.856, a2: 0.966, a3: 0.989}}
  - {dataset: rc-night, protocol: rnw-robotcar@1, method: "RNW: full method", label: Full Method, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 0.121, sq_rel: 0.520, rmse: 2.902, rmse_log: 0.163, a1: 0.879, a2: 0.969, a3: 0.990}}
  # --- nuScenes-Night -----------------------------------------------------------------------------
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: MonoDepth2, label: MonoDepth2, source: published, citation: *rnw, table: Ablation, note: "baseline",
     metrics: {abs_rel: 1.185, sq_rel: 42.306, rmse: 21.613, rmse_log: 1.570, a1: 0.184, a2: 0.360, a3: 0.504}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: "RNW: PBR only", label: PBR Only, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 0.325, sq_rel: 4.127, rmse: 9.881, rmse_log: 0.413, a1: 0.508, a2: 0.770, a3: 0.888}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: "RNW: MCIE only", label: MCIE Only, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 1.153, sq_rel: 40.741, rmse: 21.193, rmse_log: 1.511, a1: 0.202, a2: 0.377, a3: 0.521}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: "RNW: SBM only", label: SBM Only, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 0.779, sq_rel: 25.794, rmse: 16.657, rmse_log: 0.680, a1: 0.354, a2: 0.594, a3: 0.744}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: "RNW: PBR + MCIE", label: PBR + MCIE, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 0.321, sq_rel: 4.005, rmse: 9.644, rmse_log: 0.403, a1: 0.508, a2: 0.784, a3: 0.898}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: "RNW: full without I_p", label: Full without I_p, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 0.333, sq_rel: 4.467, rmse: 9.947, rmse_log: 0.417, a1: 0.509, a2: 0.772, a3: 0.888}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: "RNW: full method", label: Full Method, source: published, citation: *rnw, table: Ablation,
     metrics: {abs_rel: 0.315, sq_rel: 3.793, rmse: 9.641, rmse_log: 0.403, a1: 0.508, a2: 0.778, a3: 0.896}}
