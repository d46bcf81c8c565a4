# The STRAS robot (ICube, Strasbourg): two cable-driven flexible instruments seen by the
# endoscope camera. Every convention is written in docs/robot.md. Units: mm, deg.
name: stras
instruments:
  # Joint order inside an instrument is always (t, r, b): translation [mm], rotation [deg],
  # bending [mm] (difference of the two cable lengths).
  - name: left
    # Sections proximal -> distal. The first is the sheath whose visible length is set by the
    # translation joint, the bending one bends with constant curvature, the rest are rigid.
    sections:
      - {name: sheath, length: 60.0, diameter: 3.5}
      - {name: bending, length: 18.5, diameter: 3.5}
      - {name: rigid, length: 15.8, diameter: 3.3}
      - {name: tool, length: 10.0, diameter: 2.8}
      - {name: jaws, length: 15.0, diameter: 0.35}
    bending_section: 1
    # Channel exit frame -> camera frame: p_cam = R(axis, angle) p_exit + translation.
    exit:
      axis: [0.0, -1.0, 0.0]
      angle_deg: 10.0
      translation: [-13.3, 6.2, 0.0]
  - name: right
    sections:
      - {name: sheath, length: 60.0, diameter: 3.5}
      - {name: bending, length: 18.5, diameter: 3.5}
      - {name: rigid, length: 15.8, diameter: 3.3}
      - {name: tool, length: 3.0, diameter: 2.8}
      - {name: jaws, length: 15.0, diameter: 0.35}
    bending_section: 1
    exit:
      axis: [0.0, 1.0, 0.0]
      angle_deg: 10.0
      translation: [13.3, 6.2, 0.0]
camera:
  # Intrinsics for the native 760 x 570 image; pixel centres at integer coordinates (OpenCV).
  width: 760
  height: 570
  fx: 428.42
  fy: 417.50
  cx: 393.85
  cy: 274.88
  # OpenCV order (k1, k2, p1, p2, k3). Applied only where `distortion: true` is asked for.
  dist: [-0.392, 0.171, 0.001, 0.0002, -0.038]
  near: 2.0   # mm; geometry closer to the image plane than this is clipped
joints:
  # Sampling ranges of the semi-synthetic generator and the [0, 1] normalisation of the networks.
  # r and b: the 1st-99th percentiles of recorded STRAS motor data (6255 frames). t: the recorded
  # widths (left -31..8, right -30..18) shifted, because the motor zero is not our geometric zero
  # (t = 0: bending section starts at the exit); unshifted, most frames would be retracted.
  # Measured (80k uniform samples in these ranges, undistorted projection at 760 x 570, clipped
  # at z >= near; method in docs/robot.md "Default joint ranges"): frames with >= 10 mm of centre
  # line inside the image: left 99.8 %, right 90.3 %, both 90.1 %; tip inside the image: left
  # 93.2 %, right 79.0 %. Frames with t < 0 (bending section partly retracted): left 38.5 %
  # (up to 15 of its 18.5 mm inside), right 2.0 % (up to 1 mm). The right arm leaves the view
  # when it bends outwards (b < -1.5 mm at small t), so more retraction costs view there
  # (right -10..38: 84 % in view).
  ranges:
    left_t: [-15.0, 24.0]   # recorded -31..8 shifted by +16 mm
    left_r: [-84.0, 16.0]
    left_b: [-4.8, 0.5]
    right_t: [-1.0, 47.0]   # recorded -30..18 shifted by +29 mm
    right_r: [-50.0, 65.0]
    right_b: [-4.6, 4.6]
  # Standard deviation of the Gaussian noise that turns k into a simulated measurement k_s.
  noise_sigma:
    left_t: 8.0
    left_r: 20.6
    left_b: 1.09
    right_t: 4.0
    right_r: 16.4
    right_b: 0.97
