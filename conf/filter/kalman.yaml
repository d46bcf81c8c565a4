# Constant-velocity Kalman filter per joint, with innovation gating. Values per joint kind:
# t translation (mm), r rotation (deg), b bending (mm). docs/predict.md, "Temporal filters".
# Defaults chosen as conf/filter/one_euro.yaml's (docs/studies/temporal-filters.md).
name: kalman
measurement_std: {t: 2.0, r: 5.0, b: 0.3}     # unit: used when a frame has no std of its own
accel_noise: {t: 30.0, r: 90.0, b: 4.5}       # unit/s^1.5: velocity random walk, q = accel_noise^2
velocity_std0: {t: 20.0, r: 50.0, b: 3.0}     # unit/s: the velocity's std at a (re)start
gate: 4.0                  # reject a measurement more than 4 innovation std from the prediction
max_rejections: 5          # after 5 rejections in a row, restart the joint on the measurement
max_gap_s: 0.5             # a longer step between frames restarts the filter
