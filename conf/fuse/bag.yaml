# `uwpose predict --fuse`: where a bag's vehicle sensors are (uwpose.sensor_bag; docs/fusion.md,
# "On the vehicle"). Unknown keys are errors; `--sensor-set KEY=VALUE` overrides one.
# The filter's own settings (noise, gates, the depth and DVL standard deviations) are
# conf/fuse/default.yaml's (`--fuse-set KEY=VALUE`).
topics:
  imu: null                # sensor_msgs/msg/Imu (required); null: the bag's only Imu topic
  depth: null              # sensor_msgs/msg/FluidPressure, Pa; null: the only one (none: no depth)
  dvl: null                # TwistWithCovarianceStamped or TwistStamped in the DVL frame; likewise
# Pressure P (Pa) -> world height of the sensor: z = surface_z - (P - surface_pressure) /
# (water_density * gravity), as `uwpose ingest` converts it (conf/ingest sensors.pressure;
# the built-in tank recordings: water_density 997, surface_z 0.92).
pressure:
  water_density: 1000.0    # kg/m^3 (fresh water 997-1000, sea water about 1025)
  surface_pressure: 101325.0   # Pa, the air pressure on the water
  surface_z: 0.0           # world height of the water surface (m)
  gravity: 9.81            # m/s^2
# Where the sensors sit in the body (= IMU) frame: {position: [x, y, z], quaternion:
# [w, x, y, z]}; null: from the bag's /tf_static (IMU frame_id -> the image, pressure and
# DVL frame_ids, through any chain of static transforms).
extrinsics:
  T_body_camera: null      # the camera optical frame (T_BC)
  T_body_depth: null       # the pressure sensor (only its position matters)
  T_body_dvl: null         # the DVL frame
