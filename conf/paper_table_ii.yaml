# The paper's Table II: results on the semi-synthetic test set (Sestini et al., "A Kinematic
# Bottleneck Approach for Pose Regression of Flexible Surgical Instruments Directly From Images",
# IEEE RA-L 2021, Table II; /work/shared/paper/kinematic-bottleneck-ral2021.tex, tab:semi-synth).
# Laid out like results.json's `methods`: method -> instrument -> results key (MAE in mm / deg,
# lower is better; IoU of the re-projected masks, higher is better). Read by strasnet.bench.accuracy
# (beside the primary configs: a folder of conf/ would be a Hydra config group).
setting: 570 x 760, 20400 training frames, ResNet-50, 100 epochs
methods:
  raw_ks:
    left: {t_mae_mm: 6.40, r_mae_deg: 16.40, b_mae_mm: 0.87, iou: 0.244}
    right: {t_mae_mm: 3.21, r_mae_deg: 13.07, b_mae_mm: 0.77, iou: 0.422}
  bsup_ks:
    left: {t_mae_mm: 4.00, r_mae_deg: 10.30, b_mae_mm: 0.73, iou: 0.646}
    right: {t_mae_mm: 1.85, r_mae_deg: 7.05, b_mae_mm: 0.49, iou: 0.646}
  bsup_soft_ks:
    left: {t_mae_mm: 4.27, r_mae_deg: 11.00, b_mae_mm: 0.62, iou: 0.355}
    right: {t_mae_mm: 2.13, r_mae_deg: 6.97, b_mae_mm: 0.50, iou: 0.620}
  ours:
    left: {t_mae_mm: 1.75, r_mae_deg: 6.02, b_mae_mm: 0.47, iou: 0.738}
    right: {t_mae_mm: 1.17, r_mae_deg: 3.61, b_mae_mm: 0.30, iou: 0.854}
# The accuracy benchmark's bar: ours better than raw k_s on every joint of every instrument by at
# least the paper's left-instrument ratios raw k_s / ours (6.40 / 1.75, 16.40 / 6.02, 0.87 / 0.47,
# rounded down to one decimal), better than both baselines on every joint, and its IoU above the
# paper's (methods.ours.<instrument>.iou above); and, with the oracle_k row (psi on the true k, the
# ceiling at the benchmark's size), ours closing at least `gain_share` of the gain raw k_s -> oracle
# on every joint and IoU where the oracle beats raw k_s. A target the oracle itself misses is
# reported as not reachable at that size.
bar:
  gain_share: 0.9
  ratio: {t_mae_mm: 3.6, r_mae_deg: 2.7, b_mae_mm: 1.8}
  baselines: [bsup_ks, bsup_soft_ks]
