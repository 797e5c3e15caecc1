# @package _global_
# Demo profile: small crops (56-64 px) of a few hundred images, FROM RANDOM
# INITIALISATION, on a 2-core CPU in about a minute per model. Measured on the
# built-in tank and simulator scenes (see the training report); the paper profile
# (224 px, ImageNet weights, GPU) is conf/train/experiment/paper.yaml.
#   uwpose train experiment=demo model=poselstm_resnet50 data.name=tank1
defaults:
  - override /scheduler: onecycle   # warm-up then anneal: fast, stable from scratch
  - override /trainer: cpu

# The recipe is the winner of benchmarks/ablate_recipe.py (docs/recipe.md), chosen on
# validation medians: metric loss with beta 0.5 (conf/loss/metric.yaml), batch 32, no
# gradient clipping, no auxiliary heads.
data:
  batch_size: 32         # 16 was unstable under the one-cycle peak (tank 2: 4.6 -> 25 cm)
  # data.progressive stays off: smaller early epochs saved about 15 % of the step time
  # here and made 8 of the 12 demo cells worse (docs/recipe.md, "Progressive resizing").
model:
  pretrained: none
  aux_heads: false       # PoseNet's auxiliary regressors: no better here, and slower
  dropout: 0.1           # 0.5 (paper) slows learning a lot in a handful of epochs
  zero_init_residual: true  # ResNets start as identity blocks: trains from scratch in few epochs
optimizer:
  lr: ${demo_peak_lr.${model.backbone}}   # the one-cycle peak of the model's backbone
  weight_decay: 0.0
# The one-cycle peak learning rate that trains each backbone from scratch here, measured
# on validation with 3 seeds (docs/recipe.md, "Learning rate per backbone"). A plain
# `optimizer.lr=...` on the command line still wins.
demo_peak_lr:
  googlenet: 1.0e-3      # 3e-3: the simulator's validation median 0.21 -> 0.34 m
  resnet50: 3.0e-3       # 1e-3 undertrains it in 10 epochs: tank 2 8.9 -> 6.0 cm (PoseNet
                         # head), 14.5 -> 6.1 cm (LSTM head)
  resnet18: 1.0e-3       # not measured: the earlier common value
  resnet34: 1.0e-3       # not measured
  mobilenet_v3_large: 1.0e-3  # not measured
  efficientnet_b0: 1.0e-3     # not measured
trainer:
  max_epochs: 10
  # No clipping: at 5 it cut most steps short (simulator 0.24 -> 0.79 m, tank 2 4.6 -> 18 cm).
  gradient_clip_val: null
