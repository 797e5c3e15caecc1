# @package _global_
# The paper's crop on a CPU: 256 px images centre-cropped to 224, FROM RANDOM
# INITIALISATION. GoogLeNet on a 320 x 240 tank 1 recording of 1024 training frames:
# 17 epochs train in 7.6-8.2 min on 2 cores in bf16 (AMD Zen 5; 15 epochs took 7.3 min on
# the Xeon with AMX) and reach a test median of 1.45-1.67 cm over three seeds, 2.0-2.3x
# better than the better retrieval (DenseVLAD, 3.35 cm); at 15 epochs one seed in three
# fell short of 1.5x (docs/recipe.md; benchmarks/profile_cpu224.py runs the whole
# profile). The demo's recipe at the paper's crop.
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
  max_epochs: 17   # 15: seed 42 only 1.21x better than retrieval
