# The corpus of bad inputs of tests/test_reliability.py (docs/reliability.md): each one must be
# refused with a one-line `error: ...` naming the culprit (`culprit`, a substring of stderr or of
# check-data's report), the exit code given, and no traceback.
#
# datasets: each is a good 12-frame dataset (tests/conftest.py) with one edit, run through
# `strasnet check-data` (exit `check_data`) and `strasnet fit stage=baseline` (exit 1), and
# through `strasnet test` where `test` is given. Edits: `cell: [row, column, value]` (row 1 is
# the first frame), `csv: TEXT` replaces frames.csv's last line, `file: [path, TEXT]` writes a
# file (TEXT null: removes it), `split: [from, to]` moves every frame of a split.
datasets:
  - {id: ks-1e300, cell: [2, ks_left_t, "1e300"], culprit: "frames.csv row 2: column ks_left_t: 1e+300 is not finite in float32"}
  - {id: ks-far-outside, cell: [3, ks_right_r, "36000"], culprit: "frames.csv row 3: column ks_right_r: 36000 deg is far outside"}
  - {id: k-far-outside, cell: [4, k_left_b, "-500"], culprit: "frames.csv row 4: column k_left_b: -500 mm is far outside"}
  - {id: ks-nan, cell: [1, ks_left_r, "nan"], culprit: "frames.csv row 1: column ks_left_r: nan is not finite"}
  - {id: ks-inf, cell: [5, ks_right_b, "-inf"], culprit: "frames.csv row 5: column ks_right_b: -inf is not finite"}
  - {id: ks-text, cell: [2, ks_right_t, "twelve"], culprit: "frames.csv row 2: column ks_right_t: 'twelve' is not a number"}
  - {id: ks-empty, cell: [6, ks_left_b, ""], culprit: "frames.csv row 6: column ks_left_b is empty"}
  - {id: bad-split, cell: [2, split, "training"], culprit: "frames.csv row 2: split 'training'"}
  - {id: bad-frame-id, cell: [3, frame, "-4"], culprit: "frames.csv row 3: frame '-4'"}
  - {id: duplicate-frame-id, cell: [3, frame, "0"], culprit: "frames.csv row 3: frame id 0 already used in row 1"}
  - {id: image-outside-root, cell: [2, image, "../../etc/passwd"], culprit: "frames.csv row 2"}
  - {id: missing-image, cell: [4, image, "images/999999.png"], culprit: "images/999999.png"}
  - {id: truncated-row, csv: "11,images/000011.png,2,train,1.0", culprit: "frames.csv row 12"}
  - {id: corrupt-png, file: [images/000002.png, "not a png"], culprit: "images/000002.png"}
  - {id: corrupt-mask, file: [masks/000003_left.png, ""], culprit: "masks/000003_left.png"}
  - {id: no-meta, file: [meta.yaml, null], culprit: "meta.yaml"}
  - {id: meta-not-yaml, file: [meta.yaml, "name: [unclosed"], culprit: "meta.yaml"}
  - {id: no-frames-csv, file: [frames.csv, null], culprit: "frames.csv"}
  - {id: empty-frames-csv, file: [frames.csv, ""], culprit: "frames.csv"}
  - {id: no-train-split, split: [train, val], culprit: "no frame in split 'train'"}
  - {id: no-val-split, split: [val, train], check_data: 0, culprit: "no validation frame"}
  - {id: no-test-split, split: [test, train], check_data: 0, fit: 0, test: 1, culprit: "no test frame"}

# checkpoints: each given as `ckpt=` to `strasnet test stage=baseline` and as `resume=` to
# `strasnet fit stage=baseline`. `make`: missing, empty, truncated (the first 5000 bytes of a
# good one), text, or other-stage (a physical module's checkpoint).
checkpoints:
  - {id: missing, make: missing, culprit: "no such file"}
  - {id: empty, make: empty, culprit: "the file is empty"}
  - {id: truncated, make: truncated, culprit: "not a readable strasnet checkpoint"}
  - {id: text, make: text, culprit: "not a readable strasnet checkpoint"}
  - {id: other-stage, make: other-stage, culprit: "is a PhysicalModuleTask checkpoint"}

# arguments: `strasnet ARGS` ({out}: a new folder; {file}: an existing file; {busy}: a non-empty
# folder; {ds}: a good dataset), exit `code`.
arguments:
  - {id: seed-negative, args: [generate, "{out}", --seed, "-1"], code: 2, culprit: "--seed -1"}
  - {id: size-huge, args: [generate, "{out}", --size, 99999x99999], code: 2, culprit: "--size 99999x99999: each side must be between 4 and 4096"}
  - {id: size-text, args: [generate, "{out}", --size, big], code: 2, culprit: "--size"}
  - {id: size-tiny, args: [generate, "{out}", --size, 2x2], code: 2, culprit: "--size 2x2"}
  - {id: days-too-many, args: [generate, "{out}", --frames, "60", --days, "100"], code: 2, culprit: "--days 100 for 60 frames"}
  - {id: frames-huge, args: [generate, "{out}", --frames, "99999999999"], code: 2, culprit: "--frames 99999999999"}
  - {id: frames-zero, args: [generate, "{out}", --frames, "0"], code: 2, culprit: "--frames"}
  - {id: out-not-empty, args: [generate, "{busy}", --frames, "6"], code: 1, culprit: "exists and is not empty"}
  - {id: out-under-a-file, args: [generate, "{file}/ds", --frames, "6", --size, 16x20], code: 2, culprit: "{file} is not a folder"}
  - {id: no-backgrounds, args: [generate, "{out}", --frames, "6", --backgrounds, "{out}-none"], code: 1, culprit: "{out}-none"}
  - {id: no-robot, args: [generate, "{out}", --frames, "6", --robot, "{out}-robot.yaml"], code: 1, culprit: "{out}-robot.yaml"}
  - {id: check-data-kind, args: [check-data, "{ds}", --kind, vivo], code: 2, culprit: "--kind"}
  - {id: fit-no-stage, args: [fit, "data.root={ds}"], code: 2, culprit: "stage"}
  - {id: fit-unknown-stage, args: [fit, stage=nope, "data.root={ds}"], code: 2, culprit: "stage/nope"}
  - {id: fit-unknown-key, args: [fit, stage=baseline, "data.root={ds}", data.bach_size=4], code: 2, culprit: "data.bach_size"}
  - {id: fit-batch-zero, args: [fit, stage=baseline, experiment=smoke, "data.root={ds}", data.batch_size=0], code: 2, culprit: "batch_size 0"}
  - {id: fit-bad-fold, args: [fit, stage=baseline, experiment=smoke, data=invivo, "data.root={ds}", data.fold=7], code: 1, culprit: "fold=7"}
  - {id: fit-no-data, args: [fit, stage=baseline, experiment=smoke, "data.root={out}"], code: 1, culprit: "{out}: is not a folder"}
  - {id: test-no-ckpt, args: [test, stage=baseline, experiment=smoke, "data.root={ds}"], code: 2, culprit: "needs ckpt=PATH"}
  - {id: cv-one-day, args: [cv, experiment=smoke, data=invivo, "data.root={ds1}"], code: 1, culprit: "leave-one-day-out cross-validation needs 2 or more days"}
  - {id: report-missing, args: [report, "{out}"], code: 1, culprit: "{out}"}
  - {id: demo-bad-size, args: [demo, "{out}", --size, "0x5"], code: 2, culprit: "--size"}

# imports: `strasnet import {out} --recording video.mp4 --joints joints.csv --mapping mapping.yaml
# --masks masks --video-start 0.2 --offset 0.05` of a good hand-made session
# (tests/helpers/recording.py: 12 frames, a log at 100 Hz with ms stamps in column `stamp` and
# motor columns m0..m5) with one edit, exit `code`; OUT must not exist afterwards. Edits:
# `log_cell: [row, column, value]` (row 1: the first after the header), `log_drop: column`,
# `log_rows: N` (keep N rows), `log_shift: S` (seconds added to every stamp), `video: empty |
# corrupt | blank` (blank: 12 grey frames), `mapping: [key, sub-key, value]`, `mapping_rename:
# [joint, new name]`, `frame_times: TEXT` (passed with --frame-times), `manifest: MAPPING` (written
# beside the session and given alone with --manifest), `args` (appended; --find-offset drops
# --offset), `out: busy` (a non-empty OUT, left untouched), `requires: MODULE` (skipped unless it
# imports).
imports:
  - {id: log-time-back, log_cell: [5, stamp, "10"], code: 1, culprit: "joints.csv row 5 column stamp: time 10 goes back from row 4's 30"}
  - {id: log-time-duplicate, log_cell: [5, stamp, "30"], code: 1, culprit: "joints.csv row 5 column stamp: time 30 duplicates row 4's 30"}
  - {id: log-nan, log_cell: [7, m2, "nan"], code: 1, culprit: "joints.csv row 7 column m2: nan is not a finite number"}
  - {id: log-text, log_cell: [8, m4, "n/a"], code: 1, culprit: "joints.csv row 8 column m4: 'n/a' is not a number"}
  - {id: log-empty-cell, log_cell: [9, m1, ""], code: 1, culprit: "joints.csv row 9 column m1: empty cell"}
  - {id: log-far-outside, log_cell: [3, m0, "1e6"], code: 1, culprit: "joints.csv row 3 column m0: joint left_t"}
  - {id: log-missing-joint-column, log_drop: m3, code: 1, culprit: "joints.csv: missing joint column(s) m3 (joint right_t)"}
  - {id: log-missing-time-column, log_drop: stamp, code: 1, culprit: "joints.csv: no time column 'stamp'"}
  - {id: log-one-row, log_rows: 1, code: 1, culprit: "joints.csv: holds 1 row(s)"}
  - {id: log-no-overlap, log_shift: 100, code: 1, culprit: "joints.csv (log clock 100.000 .. 101.500 s) does not overlap"}
  - {id: video-corrupt, video: corrupt, code: 1, culprit: "video.mp4: not a readable video"}
  - {id: video-empty, video: empty, code: 1, culprit: "video.mp4: the file is empty (0 bytes)"}
  - {id: mapping-unknown-joint, mapping_rename: [left_t, left_x], code: 1, culprit: "mapping.yaml: joints.left_x: the robot 'stras' has no joint 'left_x'"}
  - {id: mapping-missing-joint, mapping_rename: [right_b, null], code: 1, culprit: "mapping.yaml: joints: missing robot joint(s) right_b"}
  - {id: mapping-unknown-column, mapping: [joints, left_b, {column: m9}], code: 1, culprit: "joints.csv: missing joint column(s) m9 (joint left_b) (named by"}
  - {id: mapping-bad-unit, mapping: [time, unit, min], code: 1, culprit: "mapping.yaml: time.unit 'min' is not one of s, ms, us, ns"}
  - {id: frame-times-short, frame_times: "frame,time\n0,0.2\n1,0.3\n", code: 1, culprit: "frame_times.csv: lists 2 of the 12 frames"}
  - {id: frame-times-beyond, frame_times: "frame,time\n0,0.2\n12,0.3\n", code: 1, culprit: "frame_times.csv row 2 column frame: frame 12 is not in"}
  - {id: options-count, args: [--video-start, "0"], code: 2, culprit: "--video-start given 2 time(s) for 1 --recording(s)"}
  - {id: manifest-unknown-key, manifest: {sessions: [{recording: video.mp4, joints: joints.csv, mapping: mapping.yaml, mask: masks}]}, code: 1, culprit: "recording.yaml: sessions[0]: unknown key 'mask'"}
  - {id: out-not-empty, out: busy, code: 1, culprit: "exists and is not empty; pass --overwrite"}
  - {id: offset-no-signal, video: blank, args: [--find-offset], requires: strasnet.data.recording.offset, code: 1, culprit: "--find-offset"}
