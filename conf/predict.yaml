# Configuration of `strasnet predict MODEL INPUT --out DIR` (src/strasnet/inference/predict.py).
# The command's options set these; any key can also be given as KEY=VALUE after the options,
# e.g. `strasnet predict model.pt clip.mp4 --out pred --filter kalman filter.max_gap_s=0.5`.
defaults:
  - filter: one_euro   # none | one_euro | kalman (conf/filter/)
  - _self_

# How psi runs (src/strasnet/inference/runtime.py): auto is the fastest measured path among the
# exact ones (float32, float32-cl; onnx given its file) and the lossy ones (bf16-cl, bf16-model-cl
# on a CPU with AVX-512 BF16 / AMX; onnx-int8 carried in the model file) that the model file's
# accuracy check passed (`strasnet check-backends MODEL DATA`; without a check: the exact ones
# only); float32 is the switch back.
backend: auto          # auto | float32 | float32-cl | bf16 | bf16-cl | bf16-model-cl | onnx | onnx-int8
onnx: null             # the ONNX file for backend=onnx / onnx-int8 (strasnet export ... --onnx / --int8)
batch: 16              # frames per psi call; 1 gives the lowest latency
fps: null              # frame rate of image folders and untimed datasets (default 25)
split: null            # a dataset's split to predict (train | val | test); null: every frame
tta: false             # photometric test-time augmentation (8 views a frame; fills the std columns)
fit_score: auto        # auto: when the model file carries the decoder | on | off
fit_backend: auto      # how the fit score runs: auto (the fastest measured of float32, float32-cl, onnx
                       # and, with native bf16, bf16; float32 when backend is) | float32 | float32-cl |
                       # onnx | bf16 (src/strasnet/inference/fit_score.py)
threads: null          # torch's (and ONNX Runtime's) intra-op threads for psi and the fit score; null:
                       # the cores torch sees, shared with decoding, drawing and encoding (1 when other
                       # jobs share the cores)

overlay:
  draw: filtered       # which prediction the overlay draws: filtered | raw
  predicted_color: [40, 230, 90]   # green (strasnet.render.overlay.PREDICTED_COLOR)
  ks_color: [255, 150, 20]         # orange: the measured k_s
  alpha: 0.35          # opacity of the predicted silhouette (k_s: half of it)
  distortion: false    # draw through the camera's lens model (real endoscope frames); the
                       # generator's images are rendered without it
  preset: veryfast     # x264's preset of a video overlay (crf 18): at 570 x 760 veryfast took half of
                       # fast's CPU time a frame, at 0.4 dB lower PSNR and a file no larger

# A live source: a camera (/dev/videoN, camera:N), a stream URL (rtsp, udp, tcp, http, srt, ...)
# or standard input (-) (src/strasnet/inference/live.py, docs/predict.md). A live run uses
# batch 1 unless --batch is given: then psi takes what is queued, up to batch frames.
live:
  max_latency_s: null  # drop (and count) a frame older than this when psi would take it; null: none
  duration_s: null     # stop after this many seconds of reading; null: at the stream's end
  frames: null         # stop after this many frames read from the source
  timeout_s: 10        # seconds to wait for a URL or camera to open and, after that, for its next data
  queue: 32            # decoded frames held between the reader and psi
  format: null         # FFmpeg's input format (its -f) where probing cannot tell: mpegts, h264, v4l2, ...
  options:             # FFmpeg options of the input, strings (add one: +live.options.video_size=640x480)
    probesize: "32"    # open on the first packets of the stream ...
    analyzeduration: "0"  # ... instead of seconds of it
