# Configuration of `strasnet predict MODEL INPUT --out DIR` (src/strasnet/inference/predict.py).
# The command's options set these; any key can also be given as KEY=VALUE after the options,
# e.g. `strasnet predict model.pt clip.mp4 --out pred --filter kalman filter.max_gap_s=0.5`.
defaults:
  - filter: one_euro   # none | one_euro | kalman (conf/filter/)
  - _self_

# How psi runs (src/strasnet/inference/runtime.py): auto is the fastest measured path that keeps
# accuracy (bf16 with channels_last on a CPU with AVX-512 BF16 / AMX); float32 is the switch back.
backend: auto          # auto | float32 | bf16 | bf16-cl | onnx
onnx: null             # the ONNX file for backend=onnx (strasnet export ... --onnx)
batch: 16              # frames per psi call; 1 gives the lowest latency
fps: null              # frame rate of image folders and untimed datasets (default 25)
split: null            # a dataset's split to predict (train | val | test); null: every frame
tta: false             # photometric test-time augmentation (8 views a frame; fills the std columns)
fit_score: auto        # auto: when the model file carries the decoder | on | off

overlay:
  draw: filtered       # which prediction the overlay draws: filtered | raw
  predicted_color: [40, 230, 90]   # green (strasnet.render.overlay.PREDICTED_COLOR)
  ks_color: [255, 150, 20]         # orange: the measured k_s
  alpha: 0.35          # opacity of the predicted silhouette (k_s: half of it)
  distortion: false    # draw through the camera's lens model (real endoscope frames); the
                       # generator's images are rendered without it
