# default callbacks + early stopping on the validation selection score (train.yaml `selection`).
defaults:
  - default
  - _self_
early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: val/score
  mode: min
  patience: 10
  min_delta: 0.0
