# A test robot that is not STRAS: three instruments with their own sections, diameters, channel
# exits and joint ranges, and a camera of its own. It exists to show that a robot is only data
# (tests/test_tri_robot.py generates, checks, loads and renders a dataset of it); the numbers are
# made up, chosen so that every instrument is in view in most frames.
name: tri
instruments:
  # Left of the lens, pointing a little inwards (towards +x).
  - name: grasper
    sections:
      - {name: sheath, length: 50.0, diameter: 3.0}
      - {name: bending, length: 20.0, diameter: 3.0}
      - {name: rigid, length: 10.0, diameter: 2.8}
      - {name: jaws, length: 12.0, diameter: 0.6}
    bending_section: 1
    exit:
      axis: [0.0, 1.0, 0.0]
      angle_deg: 8.0
      translation: [-10.0, 7.0, 0.0]
  # Right of the lens, pointing inwards (towards -x); a collar between sheath and bend.
  - name: hook
    sections:
      - {name: sheath, length: 45.0, diameter: 2.6}
      - {name: collar, length: 3.0, diameter: 2.8}
      - {name: bending, length: 15.0, diameter: 2.6}
      - {name: tool, length: 8.0, diameter: 2.0}
    bending_section: 2
    exit:
      axis: [0.0, -1.0, 0.0]
      angle_deg: 8.0
      translation: [10.0, 7.0, 0.0]
  # Above the lens, pointing downwards (towards +y); a thick probe with a short rigid tip.
  - name: probe
    sections:
      - {name: sheath, length: 55.0, diameter: 4.0}
      - {name: bending, length: 25.0, diameter: 4.0}
      - {name: tip, length: 6.0, diameter: 3.0}
    bending_section: 1
    exit:
      axis: [-1.0, 0.0, 0.0]
      angle_deg: 10.0
      translation: [0.0, -9.0, 0.0]
camera:
  # 4:3 sensor, wider field of view than STRAS.
  width: 640
  height: 480
  fx: 360.0
  fy: 362.0
  cx: 322.0
  cy: 236.5
  dist: [-0.21, 0.045, 0.0005, -0.0003, 0.0]
  near: 1.5
joints:
  ranges:
    grasper_t: [0.0, 30.0]
    grasper_r: [-60.0, 60.0]
    grasper_b: [-3.0, 3.0]
    hook_t: [-5.0, 25.0]
    hook_r: [-120.0, 30.0]
    hook_b: [-2.0, 2.5]
    probe_t: [2.0, 35.0]
    probe_r: [-45.0, 45.0]
    probe_b: [-4.0, 4.0]
  noise_sigma:
    grasper_t: 3.0
    grasper_r: 12.0
    grasper_b: 0.6
    hook_t: 2.5
    hook_r: 15.0
    hook_b: 0.4
    probe_t: 4.0
    probe_r: 10.0
    probe_b: 0.8
