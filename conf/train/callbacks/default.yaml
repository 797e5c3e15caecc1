# best_checkpoint is required: run_dir/best.ckpt, lowest validation score (train.yaml
# `selection`), weights and hyperparameters only. last_checkpoint: run_dir/last.ckpt, the
# full training state for resume. Set an entry to null to drop it.
best_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}
  filename: best
  monitor: val/score
  mode: min
  save_top_k: 1
  save_last: false
  save_weights_only: true
  auto_insert_metric_name: false
  enable_version_counter: false
last_checkpoint:            # monitor null + top 1: the latest epoch, overwritten
  _target_: uwpose.models.callbacks.LastCheckpoint
  # Written at an epoch's end once this many seconds of training have passed since
  # the last write, and after the last epoch (0: every epoch). A kill loses at most this
  # plus an epoch; writing 150-330 MB after each short demo epoch cost ~15 % of training.
  min_interval_s: 60
  dirpath: ${run_dir}
  filename: last
  monitor: null
  save_top_k: 1
  save_last: false
  enable_version_counter: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 10
early_stopping: null
