# One-Euro filter (Casiez, Roussel, Vogel, CHI 2012), one per joint. Values per joint kind:
# t translation (mm), r rotation (deg), b bending (mm). docs/predict.md, "Temporal filters".
# Defaults chosen on generated trajectories (docs/studies/temporal-filters.md).
name: one-euro
min_cutoff: 1.0            # Hz: the cutoff when still; lower = smoother and later
beta: {t: 0.08, r: 0.02, b: 0.4}   # Hz per (unit/s): how fast the cutoff rises with the speed
d_cutoff: 1.0              # Hz: the cutoff of the speed estimate
max_gap_s: 0.5             # a longer step between frames restarts the filter
