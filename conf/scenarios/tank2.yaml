# tank2: rotation manoeuvres at 5 points (Peng et al. 2024, tank 2).
inherit: _base
description: tank yaw sweeps with some pitch and roll at 5 points
scene: tank
format: rosbag
rig: {lamp_gain: 0.1}         # the lab lights the tank; the lamps add a hotspot
frames: 4977
texture_filter_range_m: 0.7

trajectory:
  kind: sweeps
  points: [[0.0, 0.0, 0.45], [0.15, 0.22, 0.38], [0.15, -0.22, 0.52], [-0.15, -0.22, 0.4], [-0.15, 0.22, 0.5]]
  heading_deg: 0
  transit_fraction: 0.12      # share of each station's time spent moving to it
  # The vehicle's limits (peaks, not means): a pass lasts as long as its route needs to
  # stay within them; a short recording of a long route is taken at a lower frame rate.
  max_speed_mps: 0.4
  max_turn_rate_dps: 30
  max_accel_mps2: 0.3
  max_angular_accel_dps2: 30
  wobble: {position_m: 0.006, angle_deg: 0.6, band_hz: [0.03, 0.3]}
  passes:                     # yaw span, pitch and roll ranges (deg), sweep cycles and phase
    train: {yaw: [-80, 80], pitch: [0, 30], roll: [-8, 8], cycles: 2.0, phase: 0.0}
    val: {yaw: [-70, 70], pitch: [8, 22], roll: [-4, 4], cycles: 1.0, phase: 0.33}
    test: {yaw: [-75, 75], pitch: [5, 25], roll: [-6, 6], cycles: 1.0, phase: 0.66}
    # Two stations no training pass visits (between the trained ones), same sweeps.
    unexplored: {points: [[0.06, 0.1, 0.44], [-0.07, -0.08, 0.47]], yaw: [-75, 75], pitch: [5, 25], roll: [-6, 6], cycles: 1.0, phase: 0.5}
