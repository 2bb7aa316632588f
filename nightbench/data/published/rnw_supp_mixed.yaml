# Numbers published in the RNW supplementary material, "Mixed Data Training" (\label{tab.mix}): MonoDepth2 and FM
# trained on mixed daytime and nighttime nuScenes data, tested on nuScenes-Night. Typed from
# ../shared/reference/rnw_paper.tex (as printed: FM's delta_3 has four decimals there). Obtained by the paper's
# authors on the real nuScenes-Night test set.
table: Supp. mixed data
table_label: tab.mix
order: 4
digits: 3
citation: &rnw "Wang, Zhang, Yan, Li, Xu, Li, Yang. Regularizing Nighttime Weirdness: Efficient Self-supervised Monocular Depth Estimation in the Dark. ICCV 2021"
rows:
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: MonoDepth2, label: MonoDepth2, source: published, citation: *rnw, table: Supp. mixed data, note: "baseline",
     metrics: {abs_rel: 1.185, sq_rel: 42.306, rmse: 21.613, rmse_log: 1.570, a1: 0.184, a2: 0.360, a3: 0.504}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: FM, label: FM, source: published, citation: *rnw, table: Supp. mixed data, note: "baseline",
     metrics: {abs_rel: 1.138, sq_rel: 41.617, rmse: 20.848, rmse_log: 1.148, a1: 0.238, a2: 0.425, a3: 0.5650}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: MonoDepth2 (Mix), label: MonoDepth2 (Mix), source: published, citation: *rnw, table: Supp. mixed data,
     note: "trained on mixed day and night data",
     metrics: {abs_rel: 1.070, sq_rel: 38.336, rmse: 20.117, rmse_log: 1.191, a1: 0.269, a2: 0.451, a3: 0.586}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: FM (Mix), label: FM (Mix), source: published, citation: *rnw, table: Supp. mixed data,
     note: "trained on mixed day and night data",
     metrics: {abs_rel: 0.956, sq_rel: 34.052, rmse: 18.794, rmse_log: 0.798, a1: 0.305, a2: 0.507, a3: 0.652}}
  - {dataset: ns-night, protocol: rnw-nuscenes@1, method: RNW, label: Our, source: published, citation: *rnw, table: Supp. mixed data,
     metrics: {abs_rel: 0.315, sq_rel: 3.793, rmse: 9.641, rmse_log: 0.403, a1: 0.508, a2: 0.778, a3: 0.896}}
