# One-Euro filter (Casiez, Roussel, Vogel, CHI 2012), one per joint. Values per joint kind:
# t translation (mm), r rotation (deg), b bending (mm). docs/predict.md, "Temporal filters".
# Defaults measured on generated trajectories (3 sinusoids of 0.05..0.4 Hz per joint, 25 fps)
# with white noise of a third of conf/robot/stras.yaml's noise_sigma: MAE 0.53..0.67 of the raw
# one for the left arm, lag 26..48 ms.
name: one-euro
min_cutoff: 1.0            # Hz: the cutoff when still; lower = smoother and later
beta: {t: 0.08, r: 0.02, b: 0.4}   # Hz per (unit/s): how fast the cutoff rises with the speed
d_cutoff: 1.0              # Hz: the cutoff of the speed estimate
max_gap_s: 0.5             # a longer step between frames restarts the filter
