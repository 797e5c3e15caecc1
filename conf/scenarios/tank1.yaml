# tank1: lawnmower path, translations only, minimal rotation (Peng et al. 2024, tank 1).
inherit: _base
description: tank lawnmower path, translations only (0.4 x 0.6 x 0.2 m)
scene: tank
format: rosbag
rig: {lamp_gain: 0.1}         # the lab lights the tank; the lamps add a hotspot
frames: 3437
texture_filter_range_m: 0.8

trajectory:
  kind: lawnmower
  region: {x: [-0.2, 0.2], y: [-0.3, 0.3], z: [0.35, 0.55]}
  lane_axis: y                # lanes run along y (0.6 m), stepping across x (0.4 m)
  heading_deg: 0              # camera looks along +x, at the far wall
  pitch_deg: 15               # and a little down, to see the floor
  roll_deg: 0
  # The vehicle's limits (peaks, not means): a pass lasts as long as its route needs to
  # stay within them; a short recording of a long route is taken at a lower frame rate.
  max_speed_mps: 0.4
  max_turn_rate_dps: 30
  max_accel_mps2: 0.3
  max_angular_accel_dps2: 30
  wobble: {position_m: 0.004, angle_deg: 0.4, band_hz: [0.03, 0.3]}
  passes:
    train: {lanes: 9, lane_offset: 0.0, layers: [0.0, 0.5, 1.0]}
    val: {lanes: 8, lane_offset: 0.5, layers: [0.25, 0.75]}     # between the training lanes and heights
    test: {lanes: 8, lane_offset: 0.5, layers: [0.625, 0.125]}  # inside: a re-inspection
    # Outside the trained depth band (layers beyond 0 .. 1: 7 cm above and below it).
    unexplored: {lanes: 8, lane_offset: 0.5, layers: [1.35, -0.35]}
