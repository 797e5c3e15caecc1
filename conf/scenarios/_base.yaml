# Settings every scenario starts from (a scenario file overrides any key; `inherit`
# names this file). Resolved values are written to scenario.json of each recording.
size: [640, 480]              # W x H of both cameras (--size)
seed: 0                       # textures, trajectory wobble, tracking and sensor noise (--seed)
water: clear                  # conf/water/<name>.yaml (--water)
turbidity_range: [clear, very_turbid]   # --turbidity T mixes these, log-linear (T = 0 .. 1)
# The passes are separate recordings: between them the particles settle and are stirred
# up again, so each pass's particle load (scattering b and specks; not absorption) is
# the preset's x exp(N(0, water_variation)), recorded in scenario.json (--water-variation).
# An assumed spread, not a measured one; it matters in proportion to b: little in clear
# water, much in turbid water.
water_variation: 0.25
# The training pass is a session of several dives, each in its own water: its frames are
# cut into `blocks` runs of consecutive frames that cycle (in a seeded order) through
# `levels` particle loads, the quantiles of that same lognormal, so every part of the
# route is trained in more than one water. val and test draw their load inside the range
# of the training levels (a re-inspection in water that was trained on); unexplored
# draws its own freely. levels 1: one training water, the preset's.
train_water: {levels: 4, blocks: 16}
splits: {train: 0.64, val: 0.12, test: 0.12, unexplored: 0.12}   # --frames N: total over the passes
min_frames_per_pass: 3

camera:
  hfov_deg: 80                # pinhole, principal point at the image centre, no distortion
  rate_hz: 10                 # stereo pairs per second (shared left/right stamps)
  start_time_s: 1700000000    # stamp of the first image of the first pass (s since epoch)
  pass_gap_s: 60              # idle time between passes

rig:
  baseline_m: 0.08            # right camera at (+b, 0, 0) in the left camera frame (--baseline)
  lamp_gain: 1.0              # scales every lamp's intensity
  lamps:                      # positions relative to the midpoint of the two cameras,
    - position: [-0.14, -0.06, 0.0]    # optical axes (x right, y down, z forward)
      axis: [0.12, 0.1, 1.0]
      intensity: [0.5, 0.5, 0.5]
      exponent: 3              # beam falloff cos^M(theta)
    - position: [0.14, -0.06, 0.0]
      axis: [-0.12, 0.1, 1.0]
      intensity: [0.5, 0.5, 0.5]
      exponent: 3

sensor:
  exposure: auto              # auto: set once per recording from a few noise-free frames
  exposure_percentile: 99.0
  exposure_target: 0.75       # that percentile of the linear image maps here
  shot_noise: 2.5e-4          # Poisson-Gaussian: variance = shot * x + read^2 (x in 0..1)
  read_noise: 0.004
  gamma: 2.2
  highlight_knee: 0.8         # tone curve: linear up to here, then a smooth shoulder (no clipping)
  gain_reference: clear       # shutter and aperture are set for this water; darker water needs
                              # gain (more noise per grey level); null: all exposure is photons
  forward_scatter_angle: 0.02 # blur sigma (rad) per (1/m of scattering b) per m of range

render:
  subsample: null             # smooth terms (light, haze) every N pixels; null: 2 from 320 px wide
texture_filter_range_m: 1.0   # textures are prefiltered for a pixel footprint at this range
jpeg_quality: 92              # images in bags (tank)
png:                          # images in EuRoC folders (simulator): lossless PNG, OpenCV encoder.
  compression: 1              # zlib level 0..9. 1 + sub + huffman_only: 3-4x faster than zlib's
  filter: sub                 #   default on noisy images, files ~10 % larger (~535 kB at 640x480);
  strategy: huffman_only      #   0 + none stores the rows: ~8 ms less per image, files ~1.7x larger
                              # filter: none | sub | up | avg | paeth | adaptive (zlib picks per row)
                              # strategy: default | filtered | huffman_only | rle | fixed
preview: {frames_per_pass: 4, tile_width: 160, waters: [clear, coastal, turbid, very_turbid]}

# The tracker of the tank recordings (format rosbag): its measured poses in the bags.
pose_topic:
  rate_hz: 30                 # tracker rate, its own clock
  offset_s: 0.0127            # first tracker stamp relative to the first image stamp - margin
  margin_s: 0.2               # tracker runs this long before the first and after the last image
  jitter_s: 0.0015            # timing jitter of the tracker stamps (s, standard deviation)
tracking_noise: {position_m: 0.003, rotation_deg: 0.3}   # measured = true + white noise

# The vehicle's navigation sensors, in every recording (uwpose.synth.sensors; docs/sensors.md
# for the parts and where each figure comes from). Body frame B = the IMU's frame, rigidly on
# the camera rig: x forward, y left, z up (ROS REP 103). World z up, gravity (0, 0, -g).
sensors:
  body_frame: imu_link        # frame_id of the IMU messages and parent of the /tf_static extrinsics
  gravity_mps2: 9.81
  # The left camera optical frame in B (T_BC; Kalibr's T_cam_imu is its inverse): 15 cm ahead
  # of the IMU, half the baseline to the left, 5 cm below; optical z forward = body x.
  T_body_camera: {position: [0.15, 0.04, -0.05], quaternion: [0.5, -0.5, 0.5, -0.5]}
  imu:                        # TDK InvenSense ICM-20602 class (BlueROV2 Navigator / Pixhawk)
    rate_hz: 100               # plenty for a slow ROV; 200 Hz would double the messages in a bag
    gyro_noise_density: 6.98e-5     # rad/s/sqrt(Hz): datasheet 4 mdps/sqrt(Hz)
    gyro_random_walk: 2.0e-5        # rad/s^2/sqrt(Hz): assumed (no datasheet figure)
    gyro_bias_std: 8.7e-4           # rad/s (0.05 deg/s) turn-on bias left after the boot calibration: assumed
    accel_noise_density: 9.81e-4    # m/s^2/sqrt(Hz): datasheet 100 ug/sqrt(Hz)
    accel_random_walk: 3.0e-4       # m/s^3/sqrt(Hz): assumed
    accel_bias_std: 0.02            # m/s^2 turn-on bias after calibration: assumed
  depth:                      # pressure sensor (Blue Robotics Bar30 class), sensor_msgs/FluidPressure
    rate_hz: 10
    frame_id: pressure_link
    noise_m: 0.01             # white pressure noise in metres of water (assumed: thrusters, waves)
    water_density: 997.0      # kg/m^3: fresh water at 25 C (the tank)
    surface_pressure_pa: 101325.0   # air pressure on the water surface
    position: [-0.10, 0.0, 0.05]    # pressure port in B (m)
  dvl:                        # Doppler velocity log (Water Linked DVL A50 class), bottom lock
    rate_hz: 10
    frame_id: dvl_link
    noise_mps: 0.002          # white noise per ping and axis (assumed; long-term accuracy 1 mm/s)
    dropouts: {start_probability: 0.01, mean_pings: 6}   # lost bottom lock: runs of missing pings
    # DVL frame in B: 12 cm below the IMU, x forward, y right, z down (its own axes).
    T_body_dvl: {position: [0.0, 0.0, -0.12], quaternion: [0.0, 1.0, 0.0, 0.0]}
