# The fusion filter's settings (uwpose.fusion.settings; docs/fusion.md). Unknown keys are errors.
# Noise figures are densities, as datasheets give them, named as the recordings' sensor
# settings name them (conf/scenarios/_base.yaml); the defaults are the simulated IMU's, a
# low-cost MEMS part of the kind small ROVs carry (ICM-20602 class).
gravity: [0.0, 0.0, -9.81]     # g_W in the world frame (z up), m/s^2
imu:
  gyro_noise_density: 6.98e-5  # white gyro noise, rad/s/sqrt(Hz) (4 mdps/sqrt(Hz))
  accel_noise_density: 9.81e-4 # white accelerometer noise, m/s^2/sqrt(Hz) (100 ug/sqrt(Hz))
  gyro_random_walk: 2.0e-5     # gyro bias random walk, rad/s^2/sqrt(Hz)
  accel_random_walk: 3.0e-4    # accelerometer bias random walk, m/s^3/sqrt(Hz)
  max_gap: 0.1                 # s: a longer step between IMU samples is an error (dropout)
initial:                       # prior spread at the first pose, where it gives none
  position_std: 0.05           # m (only for an initial state given without covariance)
  orientation_std_deg: 2.0     # deg, likewise
  velocity_std: 0.5            # m/s: a single pose says nothing about velocity
  gyro_bias_std: 8.7e-4        # rad/s: the turn-on bias left after a boot calibration
  accel_bias_std: 0.02         # m/s^2, likewise
pose:                          # the regressor's poses
  position_std: 0.05           # m, when the pose stream carries no covariance
  orientation_std_deg: 1.0     # deg, likewise (isotropic)
  gate_probability: 0.997      # chi-square gate, 6 dof; null: use every pose
  max_rejected_run: 5          # after 5 poses in a row fail the gate the next is used without
                               # it (a run of rejections: the filter is off, not the poses); 0: never
  start_check: 3               # start at the first pose whose next 3 poses mostly (2 of 3)
                               # pass the gate when the filter starts there (a gross error in
                               # the first pose would start it wrong); 0: the first pose
depth:
  std: 0.01                    # m, where the readings carry none (the dataset tables do not):
                               # the simulated pressure noise, 1 cm of water
  gate_probability: 0.997      # 1 dof; null: use every reading
  max_rejected_run: 10         # likewise, 1 s of readings at 10 Hz
dvl:
  std: 0.002                   # m/s per axis, likewise (the simulated per-ping noise)
  gate_probability: 0.997      # 3 dof; null: use every reading
  max_rejected_run: 10         # likewise
smooth: false                  # also run the RTS smoother over the causal pass (offline)
