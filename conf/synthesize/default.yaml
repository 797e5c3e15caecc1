# Novel views from stereo depth (uwpose synthesize; docs/synthesize.md).
#   uwpose synthesize data/datasets/tank1 --out data/datasets/tank1_nvs [--set KEY=VALUE]
# For every left-camera training row with a right image: SGBM disparity with a
# left-right check -> metric depth -> the left image re-rendered at views_per_pair poses
# offset from the recorded one. Unknown keys are errors.
views_per_pair: 4          # new views per stereo pair
seed: 0                    # offsets are drawn from (seed, source id): reruns give the same views
envelope:                  # each offset component drawn uniformly in [-value, +value], in the
                           # recorded camera's optical frame; T_wc_new = T_wc_recorded * T_offset
  lateral_m: 0.03          # along camera x (right)
  vertical_m: 0.03         # along camera y (down)
  forward_m: 0.0           # along camera z (forward)
  yaw_deg: 2.0             # about camera y
  pitch_deg: 2.0           # about camera x
  roll_deg: 2.0            # about camera z
stereo:                    # OpenCV StereoSGBM on the grey images of a rectified pair
  mode: sgbm_3way          # sgbm (5 paths) | sgbm_3way (3 paths, parallel, ~2x faster, as
                           # many consistent pixels on tank1) | hh (8 paths) | hh4
  min_depth_m: 0.25        # nearest depth searched: numDisparities = f * b / min_depth_m, rounded up to 16
  block_size: 5            # matching window, pixels (odd)
  uniqueness_ratio: 10     # percent margin of the best cost over the second best
  speckle_window: 50       # connected disparity blobs smaller than this (pixels) are invalid
  speckle_range: 2         # ... where the disparity varies by at most this (pixels)
  lr_tolerance_px: 1.0     # left-right check: |d_left(x) - d_right(x - d_left(x))| <= this
  min_valid_fraction: 0.3  # a pair with fewer consistent disparities is rejected (textureless)
warp:
  splat: 2x2               # nearest: each source pixel lands on its rounded target pixel;
                           # 2x2: on the four pixels around it (closes magnification cracks)
  depth_tolerance: 0.02    # z-buffer: depths within this relative margin count as one surface
                           # (the splat closest to the pixel centre wins among them)
  sampling: bilinear       # bilinear: the colour interpolated in the source image where the
                           # pixel maps back at its winning depth; splat: the winner's own
                           # colour (positions rounded to whole pixels)
inpaint:
  method: telea            # cv2.inpaint: telea | ns (Navier-Stokes)
  radius_px: 3
reject:
  max_hole_fraction: 0.06  # a view with more pixels that no source pixel reached is rejected
