# `uwpose evaluate`: test-split metrics, predictions, trajectories and plots of one
# checkpoint, logged into the checkpoint's MLflow training run.
#   uwpose evaluate checkpoint=models/posenet_resnet50-tank1/best.ckpt data.name=tank1 \
#     out_dir=reports/eval/posenet_resnet50-tank1
defaults:
  - paths: default
  - override hydra/help: uwpose   # conf/shared/hydra/help: lists conf/shared's groups too
  - _self_

checkpoint: ???            # a best.ckpt written by `uwpose train`
train_summary: null        # default: train_summary.json beside the checkpoint
allow_missing_summary: false  # true: evaluate a checkpoint without its training summary
                           # (missing, as a killed run leaves it, or of another run: its best
                           # epoch or dataset fingerprint differs); nothing is logged to MLflow
split: test                # test (inside the training envelope) or unexplored (outside it):
                           # the held-out splits are read here and nowhere else
skip_missing_split: false  # true (or a list of splits, e.g. [unexplored]): a dataset without
                           # the split gets a metrics.json with n 0 instead of an error
out_dir: null              # default: <out_dirs[split]>/<model>-<dataset>
out_dirs:                  # where each split's outputs go unless out_dir is set: both held-out
                           # passes in one process with `uwpose evaluate -m split=test,unexplored`
  val: ${paths.reports_dir}/eval-val
  test: ${paths.reports_dir}/eval
  unexplored: ${paths.reports_dir}/eval-unexplored
device: auto               # auto (cuda if available) | cpu | cuda | cuda:N

data:
  name: ???                # dataset key, e.g. tank1; must match the checkpoint's
  root: ${paths.normalised_dir}/${data.name}
  batch_size: 64
  num_workers: 0

metrics:
  # Accuracy = fraction of frames within BOTH thresholds, [metres, degrees]
  # (tank scale: the built-in tank spans 0.4 x 0.6 x 0.2 m).
  thresholds: [[0.01, 1.0], [0.025, 2.0], [0.05, 5.0]]

timing:
  warmup_batches: 1        # excluded from inference_ms_per_image (allocator, cudnn autotune)

baselines:                 # mean pose and image retrieval (conf/baselines/default.yaml)
  enabled: true
  dir: null                # the dataset's `uwpose baselines` folder (DVC passes
                           # data/baselines/<dataset>); null: computed here, once per run
  set: []                  # with dir null: KEY=VALUE overrides of conf/baselines/default.yaml

plots:
  dpi: 120

mlflow:
  enabled: true            # log test_* metrics and artifacts into the training run
  tracking_uri: null       # default: MLFLOW_TRACKING_URI, else the train summary's

hydra:
  # conf/shared: the groups evaluate shares with train (paths, hydra/launcher).
  searchpath:
    - file://${uwpose_config_dir:}/shared
  help:
    app_name: uwpose evaluate
    header: |
      uwpose evaluate: test-split metrics of one checkpoint (metrics.json, predictions.csv,
      true.tum / pred.tum, trajectory.png, error_cdf.png, error_time.png, error_cdf.csv),
      with the mean-pose and retrieval baselines (thumbnail, DenseVLAD), logged into its
      MLflow run.
        uwpose evaluate checkpoint=models/M-D/best.ckpt data.name=D out_dir=reports/eval/M-D
    footer: |
      Required: checkpoint, data.name. Both held-out passes in one process (Hydra multirun):
        uwpose evaluate -m checkpoint=... data.name=D split=test,unexplored
      Keys of this app: checkpoint, train_summary, allow_missing_summary, split,
      skip_missing_split, out_dir, out_dirs.*, device, data.*, metrics.thresholds, timing.*, baselines.*, plots.*, mlflow.*
  run:
    dir: ${paths.log_dir}/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.log_dir}/evaluate-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
