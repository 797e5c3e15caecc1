# uwpose train: one pose regressor on one normalised dataset.
#   uwpose train model=poselstm_resnet50 data.name=tank1 trainer.max_epochs=10
#   uwpose train -m loss.beta=10,30 model.backbone=googlenet,resnet50   (sweep)
#   uwpose train experiment=demo data.name=tank1 run_dir=models/posenet_googlenet-tank1
# Groups: the folders beside this file (data model augmentation loss optimizer scheduler
# trainer callbacks logger experiment), and conf/shared's (paths, hydra/launcher).
defaults:
  - _self_
  - paths: default
  - data: normalised
  - augmentation: none    # photometric: for water that changes between dives (docs/turbidity.md)
  - model: posenet_googlenet
  - loss: metric
  - optimizer: adam
  - scheduler: none
  - trainer: cpu
  - callbacks: default
  - logger: mlflow
  - experiment: null
  - override hydra/help: uwpose   # conf/shared/hydra/help: lists conf/shared's groups too

seed: 42
# Which validation score picks best.ckpt (and stops early): `pose` = median position
# error (m) + view_distance_m x median orientation error (rad): an orientation error of
# theta shifts what the camera sees at distance d as much as a position error of d theta,
# so both count in metres at the inspection distance (1 m in the built-in tank and around
# the pipe). `position`: the median position error alone (earlier uwpose releases).
selection:
  score: pose
  view_distance_m: 1.0
# How the predicted variances are calibrated on validation after training (models with
# the variance layer; docs/uncertainty.md). `log_affine`: a shift and a slope per group
# on the log variances, fitted by NLL; it shrinks the per-frame variation towards one
# constant std where validation finds it worth little. `scale`: one factor per group,
# the per-frame variation kept whole (earlier uwpose releases); fusion outside the
# training envelope did better with it, inside worse (docs/uncertainty.md, "Shift and slope").
uncertainty_calibration: log_affine
# Where best.ckpt, last.ckpt and train_summary.json go. Default: Hydra's output
# directory, so sweep trials never overwrite each other; DVC passes models/<model>-<dataset>
# (and empties it first). A run_dir holding another run's files is refused unless resuming.
run_dir: ${hydra:runtime.output_dir}
# null: start fresh; auto: continue from run_dir/last.ckpt if present (else from epoch 0);
# or a checkpoint path. last.ckpt is written at most once a minute
# (callbacks.last_checkpoint.min_interval_s).
resume: null
# Resuming is refused when the checkpoint's seed, dataset fingerprint, image size or
# resolved configuration differ from this run's, naming the first differing key. These
# keys are not compared: where files and logs go and how often they are written, never
# what is trained. trainer.max_epochs is compared: the one-cycle and cosine schedules
# take their length from it, so a longer training is a new run.
resume_ignore:
  - resume
  - resume_ignore
  - run_dir
  - keep_last_checkpoint
  - threads
  - paths
  - logger
  - data.root              # the data itself is compared by its fingerprint
  - data.num_workers
  - data.pin_memory
  - callbacks.best_checkpoint.dirpath
  - callbacks.last_checkpoint.dirpath
  - callbacks.last_checkpoint.min_interval_s
  - callbacks.progress_bar
  - callbacks.lr_monitor
  - trainer.enable_progress_bar
  - trainer.enable_model_summary
  - trainer.log_every_n_steps
# false: delete run_dir/last.ckpt once training has completed (the DVC pipeline does:
# only an interrupted run needs it, and it is 3x the size of best.ckpt).
keep_last_checkpoint: true
# torch CPU threads (null: torch's default, one per core).
threads: null

hydra:
  # conf/shared: the groups train shares with evaluate (paths, hydra/launcher), one copy
  # for both; ${uwpose_config_dir:} is the config directory in use (uwpose.config).
  searchpath:
    - file://${uwpose_config_dir:}/shared
  help:
    app_name: uwpose train
    header: |
      uwpose train: one pose regressor on one normalised dataset, into run_dir (best.ckpt,
      last.ckpt, train_summary.json) and an MLflow run.
        uwpose train model=poselstm_resnet50 data.name=tank1 trainer.max_epochs=10
        uwpose train experiment=demo data.name=tank1 run_dir=models/posenet_googlenet-tank1
    footer: |
      A sweep (Hydra multirun; one MLflow parent run, the trials nested under it):
        uwpose train -m loss.beta=0.5,1 model=posenet_googlenet,posenet_resnet50
      Trials as processes or SLURM jobs: hydra/launcher=local_jobs | slurm_gpu (conf/shared).
      Continue an interrupted run: resume=auto run_dir=DIR.
  run:
    dir: ${paths.log_dir}/train/runs/${now:%Y-%m-%d_%H-%M-%S-%f}
  sweep:
    dir: ${paths.log_dir}/train/multiruns/${now:%Y-%m-%d_%H-%M-%S-%f}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  callbacks:
    mlflow_parent_run:
      _target_: uwpose.hydra_callbacks.ParentRunCallback
    sweep_summary:          # after the parent run: ends first, logs the table into it
      _target_: uwpose.hydra_callbacks.SweepSummaryCallback
