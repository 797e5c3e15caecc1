# simulator: spiral inspection of a vertical pipe (Peng et al. 2024, simulator), exact poses.
inherit: _base
description: spiral inspection around a vertical pipe over about 2 x 4 x 2 m
scene: pipe
format: euroc
frames: 14400
camera: {rate_hz: 20}
texture_filter_range_m: 2.0
sensors: {depth: {water_density: 1025.0}}   # sea water

trajectory:
  kind: spiral
  centre: [0.0, 0.0]
  radii: [1.0, 2.0]           # x and y semi-axes: the 2 x 4 m footprint
  pitch_deg: 12
  # The vehicle's limits (peaks, not means): a pass lasts as long as its route needs to
  # stay within them; a short recording of a long route is taken at a lower frame rate.
  max_speed_mps: 0.6
  max_turn_rate_dps: 30
  max_accel_mps2: 0.3
  max_angular_accel_dps2: 30
  wobble: {position_m: 0.01, angle_deg: 0.5, band_hz: [0.02, 0.2]}
  passes:
    train: {z: [0.4, 2.4], turns: 6, phase_deg: 0, radius_scale: 1.0, clockwise: false}
    # val and test re-inspect the trained spiral (same radius, other phases and pitch of
    # the turns); unexplored flies 20 % further out, where no training frame was taken.
    val: {z: [2.3, 0.5], turns: 2, phase_deg: 70, radius_scale: 1.0, clockwise: true}
    test: {z: [0.5, 2.3], turns: 2, phase_deg: 200, radius_scale: 1.0, clockwise: false}
    unexplored: {z: [0.6, 2.2], turns: 2, phase_deg: 130, radius_scale: 1.2, clockwise: false}
