# @package _global_
# The paper's crop on a CPU: 256 px images centre-cropped to 224, FROM RANDOM
# INITIALISATION. GoogLeNet on a 320 x 240 tank 1 recording of 1024 training frames:
# 7.2-7.3 min of training on 2 cores in bf16 (Xeon with AMX, AMD Zen 5), test median
# 1.5-2.8 cm over three seeds against nearest-neighbour retrieval's 3.9 cm (docs/recipe.md;
# benchmarks/profile_cpu224.py runs the whole profile). The demo's recipe at the paper's crop.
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
