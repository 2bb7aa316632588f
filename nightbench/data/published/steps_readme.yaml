# Numbers published in the README of the STEPS release (github ucaszyp/STEPS @ 04dfbbd, README.md, "## Test"): the
# evaluation tables its scripts print (evaluation/eval_robotcar.py at its 60 m default, evaluation/eval_nuscenes.py),
# three decimals. Each row quotes the README's table line; tests/test_leaderboard_published.py checks the numbers
# against the quote. Measured by the STEPS authors on the real benchmarks; nightbench does not recompute them.
# The denoised nuScenes row scores test images denoised with AP-BSN before prediction: a dataset fact (other input
# images), recorded as its own dataset name, not a protocol rule.
table: STEPS README
table_label: steps.readme
source_document: "github ucaszyp/STEPS @ 04dfbbd, README.md"
order: 10
digits: 3
citation: &steps "Zheng, Zhong, Li, Gao, Zheng, Jin, Wang, Zhao, Zhou, Zhang, Zhao. STEPS: Joint Self-supervised Nighttime Image Enhancement and Depth Estimation. ICRA 2023"
rows:
  - {dataset: rc-night, protocol: steps-robotcar@1, method: STEPS, label: "Test on RobotCar", source: published, citation: *steps, table: STEPS README,
     note: "RobotCar-Night at STEPS's 60 m cap",
     quote: "|   0.170   |  1.686   |  6.797  |   0.234    |  0.758  |  0.923  |  0.968  |",
     metrics: {abs_rel: 0.170, sq_rel: 1.686, rmse: 6.797, rmse_log: 0.234, a1: 0.758, a2: 0.923, a3: 0.968}}
  - {dataset: ns-night, protocol: steps-nuscenes@1, method: STEPS, label: "Test on nuScenes(without denoising)", source: published, citation: *steps, table: STEPS README,
     quote: "|   0.303   |  3.522   |  9.201  |   0.390    |  0.551  |  0.791  |  0.901  |",
     metrics: {abs_rel: 0.303, sq_rel: 3.522, rmse: 9.201, rmse_log: 0.390, a1: 0.551, a2: 0.791, a3: 0.901}}
  - {dataset: ns-night-denoised, protocol: steps-nuscenes@1, method: STEPS, label: "Test on nuScenes(with denoising)", source: published, citation: *steps, table: STEPS README,
     note: "test images denoised with AP-BSN before prediction (STEPS README, 'Train' step 1)",
     quote: "|   0.292   |  3.371   |  9.126  |   0.382    |  0.572  |  0.805  |  0.908  |",
     metrics: {abs_rel: 0.292, sq_rel: 3.371, rmse: 9.126, rmse_log: 0.382, a1: 0.572, a2: 0.805, a3: 0.908}}
