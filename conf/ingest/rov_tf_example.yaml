# Example ingest config: a ROS 1 bag from an ROV with raw stereo images, no CameraInfo,
# a Kalibr calibration and the vehicle pose in the /tf tree (odom -> base_link), the
# camera mounted on the body as given by /tf_static. Copy it next to your recording:
#
#   uwpose ingest dive.bag --out data/datasets/dive --config conf/ingest/rov_tf_example.yaml
#
# Only the keys that differ from conf/ingest/default.yaml are set.
format: rosbag
world_frame:
  name: odom
  description: "DVL/INS odometry frame: origin at the dive start, z up"
topics:
  left_image: /camera/left/image_raw       # sensor_msgs/Image, stored as lossless PNG
  right_image: /camera/right/image_raw
  left_info: null                          # intrinsics come from the camchain below
  right_info: null
  pose: /tf
  # The vehicle's sensors, if the bag has them (docs/sensors.md): tables per sequence.
  # imu: /imu/data_raw                     # sensor_msgs/Imu; its frame_id = the body frame
  # depth: /depth/pressure                 # sensor_msgs/FluidPressure (Pa)
  # dvl: /dvl/twist                        # TwistWithCovarianceStamped, DVL frame
pose:
  of: body
  tf_parent: odom
  tf_child: base_link
  T_body_camera: null                      # = /tf_static base_link -> the image frame_id
calibration: camchain.yaml                 # Kalibr; relative to the bag's folder
sync:
  method: interpolate
stereo:
  pairing: nearest                         # free-running cameras: within half a frame
splits:
  method: fraction                         # one long dive: contiguous 70 / 15 / 15 blocks
  guard: 2.0
