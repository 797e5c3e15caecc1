# @package _global_
# The paper's crop on a CPU: 256 px images centre-cropped to 224, FROM RANDOM
# INITIALISATION, on 2 cores in about 10 minutes of training for a GoogLeNet on a
# 320 x 240 recording of about a thousand training frames (bf16 where the CPU has it).
# The recipe is the demo's (docs/recipe.md), at the paper's resolution.
#   uwpose generate tank1 --out data/raw/tank1_320 --size 320x240 --frames 1600
#   uwpose ingest data/raw/tank1_320 --out data/datasets/tank1_320
#   uwpose normalise data/datasets/tank1_320 --out data/normalised/tank1_320 --size 256
#   uwpose train experiment=cpu224 data.name=tank1_320
defaults:
  - demo
  - _self_

data:
  crop: 224
trainer:
  max_epochs: 15
