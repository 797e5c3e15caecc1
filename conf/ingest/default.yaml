# Default configuration of `uwpose ingest` (raw recording -> dataset directory).
#
# Merge order, later wins: this file < the recording's ingest.yaml (used when no
# --config is given) or --config FILE < `--set KEY=VALUE ...` on the command line.
# Unknown keys are errors. Times are seconds, lengths metres, quaternions w-first
# (w, x, y, z). Every pose is converted to the project convention (T_wc, w >= 0).

# Reader plugin: auto | rosbag | euroc | tum | cambridge | sevenscenes | csv.
# auto: a single format must recognise SOURCE (a .bag file or a ROS 2 bag dir, a dir
# of bags or with bags/, a mav0 folder or a dir of them, ...), else name it here.
format: auto
name: null                 # dataset name in metadata.json; null = the --out folder name
sequences: null            # list of sequence (bag / pass) names to ingest; null = all found
workers: 2                 # threads that decode-check and write images (0 = in the reading thread)

world_frame:
  name: null               # null = frame_id of the pose messages, or the format's own name
  description: null        # free text for metadata.json: where the origin is, which axis is up

# --- ROS bags (ROS 1 .bag, ROS 2 sqlite3 and MCAP) -------------------------------------
topics:
  left_image: /stereo/left/image_raw/compressed    # sensor_msgs/(Compressed)Image
  right_image: /stereo/right/image_raw/compressed  # null = monocular
  left_info: /stereo/left/camera_info              # sensor_msgs/CameraInfo; null = from calibration/cameras
  right_info: /stereo/right/camera_info
  # geometry_msgs PoseStamped | PoseWithCovarianceStamped | TransformStamped,
  # nav_msgs/Odometry, or tf2_msgs/TFMessage (/tf, with pose.tf_parent/tf_child)
  pose: /tracking/camera_pose
  # Vehicle sensors (section "sensors" below); null = none. Each becomes a table per
  # sequence, sensors/<sequence>/<kind>.csv; a topic named here must be in every bag.
  imu: null                # sensor_msgs/Imu; its frame_id is the body frame
  depth: null              # sensor_msgs/FluidPressure (Pa), converted to the sensor's height
  dvl: null                # geometry_msgs TwistWithCovarianceStamped | TwistStamped (DVL frame)

pose:                      # rosbag, euroc, tum, csv (Cambridge / 7-Scenes give camera poses)
  of: camera               # camera: pose of the left camera optical frame; body: of a vehicle body
  tf_parent: null          # TFMessage pose topic: the world frame of the chain ...
  tf_child: null           # ... and the frame whose pose is wanted (camera or body)
  # Left camera in the body frame, {position: [x, y, z], quaternion: [w, x, y, z]}; used
  # with of: body. null = /tf_static from tf_child to the image frame_id (rosbag) or
  # cam0 T_BS (euroc).
  T_body_camera: null

# --- Image-to-pose matching, on header stamps ------------------------------------------
sync:
  method: auto             # auto | interpolate | nearest. auto = interpolate when poses come
                           # at least as fast as images, else nearest
  tolerance: 0.02          # nearest: largest |image stamp - pose stamp| accepted
  max_gap: null            # interpolate: widest pose gap bridged; null = 2.5 x median pose period
  time_offset: 0.0         # added to image stamps before matching (image clock -> pose clock)
  min_matched: 0.5         # a sequence with a smaller fraction of matched frames is an error

stereo:
  pairing: exact           # exact: same stamp | nearest: closest right image within tolerance
  tolerance: null          # nearest: null = half the median left frame period
  require: false           # true: drop left frames without a right image (else stereo_image empty)

# --- Calibration overrides (else CameraInfo / sensor.yaml / the format's own) ----------
calibration: null          # Kalibr camchain YAML (path relative to SOURCE or absolute)
cameras: null              # {left: {width, height, K: 3x3, distortion: [...]}, right: ...}
T_lr: null                 # right camera in the left camera frame {position, quaternion}

# --- Vehicle sensors (topics.imu/depth/dvl, euroc.imu/depth/dvl) -------------------------
sensors:
  # Extrinsics in the body frame (= the IMU's frame): {position: [x, y, z], quaternion:
  # [w, x, y, z]} or a 4x4 matrix. null = from the recording: /tf_static from the IMU's
  # frame_id to the image / pressure / DVL frame_id (bags), sensor.yaml T_BS (EuRoC).
  T_body_camera: null      # the left camera optical frame in the body frame (T_BC)
  T_body_depth: null       # the pressure sensor (only its position matters)
  T_body_dvl: null         # the DVL frame
  kalibr: null             # Kalibr camchain-imucam YAML: T_BC = (cam0 T_cam_imu)^-1; wins
                           # over the recording, loses to T_body_camera (path as calibration)
  # Pressure P (Pa) -> world height of the sensor: z = surface_z - (P - surface_pressure) /
  # (water_density * gravity). Fresh water 997-1000, sea water about 1025 kg/m^3.
  pressure:
    water_density: 1000.0  # kg/m^3
    surface_pressure: 101325.0   # Pa, the air pressure on the water
    surface_z: 0.0         # world height of the water surface (m)
    gravity: 9.81          # m/s^2

# --- Splits: never by shuffling neighbouring frames ------------------------------------
splits:
  # auto: names if every sequence matches one pattern below, else the format's native
  # split (Cambridge, 7-Scenes lists), else fraction.
  method: auto             # auto | names | native | time | fraction
  names:                   # split -> glob patterns on sequence (bag / pass) names; a split
                           # you do not set keeps its pattern below
    train: ["train*"]
    val: ["val*"]
    test: ["test*"]
    unexplored: ["unexplored*"]   # a held-out pass outside the training envelope
  time: null               # {train: [[t0, t1], ...], val: [...], test: [...]}, s since the
                           # sequence's first image; frames in no range are dropped
  fractions: {train: 0.7, val: 0.15, test: 0.15}  # contiguous blocks of each sequence's time span
  guard: 1.0               # fraction: frames within guard/2 of a block boundary are dropped
  # Validation carved from the training sequences, for splits that give no val rows
  # (e.g. the Cambridge / 7-Scenes train / test lists). Along each sequence's train
  # frames, `blocks` time blocks centred at (k + 0.5) / blocks of their span, `fraction`
  # of it in all, become val: between trained neighbours, like test frames, not at the
  # tail. Train frames closer than `guard` to a val frame are dropped (split_guard). A
  # sequence with fewer than 3 x blocks train frames, or that the carve would leave with
  # under a third in train, stays all train. Where stamps are not all distinct, blocks go
  # by frame order and a guard > 0 drops one neighbour each side. metadata.json
  # provenance.summary.val_from_train records the settings and what was carved.
  val_from_train:
    enabled: auto          # auto: only when the splits give no val rows | true: also when they
                           # do (val from both) | false: never
    fraction: 0.15         # of the time span of each sequence's train frames; 0 < fraction < 1
    blocks: 4              # val blocks per sequence, >= 1
    guard: 1.0             # s, >= 0

# --- Folder formats ---------------------------------------------------------------------
euroc:
  left: cam0
  right: cam1              # null = monocular
  pose: state_groundtruth_estimate0   # folder whose data.csv holds t, p xyz, q wxyz (body)
  imu: null                # e.g. imu0: data.csv "#timestamp [ns],w_RS_S xyz [rad s^-1],a_RS_S xyz [m s^-2]"
  depth: null              # e.g. depth0: data.csv "#timestamp [ns],p [Pa]"
  dvl: null                # e.g. dvl0: data.csv "#timestamp [ns],v_x,v_y,v_z [m s^-1]" (DVL frame)
tum:
  images: rgb.txt          # "timestamp filename" lines
  trajectory: groundtruth.txt         # "timestamp tx ty tz qx qy qz qw" (camera to world)
  right_images: null       # optional second list for a right camera
cambridge:                 # dataset_train.txt / dataset_test.txt (native train / test split)
  fps: 2.0                 # nominal rate giving timestamps = frame number / fps (the lists have none)
sevenscenes:               # seq-XX/frame-XXXXXX.{color.png,pose.txt}, TrainSplit.txt / TestSplit.txt
  fps: 30.0                # Kinect rate; timestamps = frame index / fps
  width: 640
  height: 480
  K: [[585.0, 0.0, 320.0], [0.0, 585.0, 240.0], [0.0, 0.0, 1.0]]   # published colour intrinsics
csv:
  file: poses.csv          # header row; columns below; paths relative to the CSV's folder
  image: image
  right_image: null        # column of right image paths, null = monocular
  timestamp: timestamp     # null = row index / csv.fps
  fps: 10.0
  position: [px, py, pz]
  quaternion: [qw, qx, qy, qz]        # column names, in w, x, y, z order
  direction: camera_to_world          # camera_to_world | world_to_camera
  sequence: null           # column holding the sequence name; null = the folder name
  split: null              # column holding train/val/test (native split); null = none
