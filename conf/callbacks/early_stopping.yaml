# default callbacks + early stopping on the validation median position error.
defaults:
  - default
  - _self_
early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: val/position_median_m
  mode: min
  patience: 10
  min_delta: 0.0
