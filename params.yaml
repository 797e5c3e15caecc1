# DVC-facing parameters of the pipeline (dvc.yaml reads them; `dvc exp run -S key=value`
# changes one). This is the `demo` profile: the whole results table on a 2-core CPU in
# under 30 minutes, on reduced frame counts, image sizes and epochs, from random
# initialisation. The paper profile (full sizes, 256 -> 224, ImageNet weights, GPU) is
# one `dvc exp run -S ...` command: README, "Profiles".
profile: demo

generate:
  seed: 1
  water: clear
  size: 160x120            # W x H of the rendered stereo images
  scenarios:               # frames = all passes (train / val / test) together
    simulator:
      frames: 1000
    tank1:
      frames: 900
    tank2:
      frames: 900

normalise:
  size: 64                 # resize to size x size (paper: 256)

train:
  crop: 56                 # centre crop (paper: 224)
  batch_size: 32
  max_epochs: 10
  beta: 0.5                # metric loss (conf/train/loss/metric.yaml): 1 cm costs like 2.3 deg
  seed: 42                 # the results table's training seed
  seeds: []                # further seeds: every model is trained and tested again with
                           # each (dvc.yaml train_seed); the report shows the spread
  experiment: demo         # conf/train/experiment/<name>.yaml: optimiser, schedule, precision

evaluate:
  batch_size: 64

# Any preset of conf/train/model/ may be listed; the corner-scanning LSTM head
# (poselstm_corners_resnet50, docs/recipe.md "The corner-scanning LSTM head") is not, to
# keep `dvc repro` short: add it here (each model trains on every dataset) or run it once
# with `dvc exp run -S 'models=[posenet_googlenet,posenet_resnet50,poselstm_resnet50,
# poselstm_corners_resnet50]'`; the report stage reads this list and shows its column.
models:
  - posenet_googlenet
  - posenet_resnet50
  - poselstm_resnet50

# Your own recordings (docs/usage.md, "Your own data"), each ingested into data/datasets/<name>;
# add <name> to `datasets` below to normalise, train, evaluate and report on it.
#   my_dive:
#     path: data/raw/my_dive           # bag file, folder of bags, mav0 folder, CSV folder...
#     format: auto                     # auto, rosbag, euroc, tum, cambridge, sevenscenes, csv
#     config: data/raw/my_dive/ingest.yaml  # keys of conf/ingest/default.yaml
#     label: My dive                   # its row in reports/results.md
recordings: {}

# What is normalised, trained and evaluated (every model on every dataset).
datasets:
  - simulator
  - tank1
  - tank2
  - tank1_aug

# The turbidity study (docs/turbidity.md; not part of `dvc repro`):
#   dvc repro studies/turbidity/dvc.yaml   -> reports/turbidity/turbidity.md
# For each water and seed: the scenario recorded (generate.size above) with that seed,
# the model trained with it (train.* above) once per augmentation and tested on the test
# pass in that water.
turbidity:
  scenario: tank1
  frames: 900              # stereo pairs over all passes
  models: [posenet_googlenet]   # any of `models` above; each: a run per water, seed, augmentation
  waters: [clear, coastal, turbid, very_turbid]   # conf/water presets, clearest first
  seeds: [1, 2, 3]         # recording and training seeds
  augmentations: [none, photometric]   # conf/train/augmentation options, the reference first
  water_variation: 0.25    # particle load spread between passes (0: constant water)

# The novel-view study (docs/novel_views.md; not part of `dvc repro`):
#   dvc repro studies/novel_views/dvc.yaml   -> reports/novel_views/novel_views.md
# Per scenario one recording (generate.* above, frames here) and four training sets: none,
# right_camera (uwpose augment), stereo_views (uwpose synthesize, conf/synthesize), and
# oracle_views (the same views, the renderer's exact images). Each trained with each seed
# for the same number of optimisation steps and evaluated on the test and unexplored passes.
novel_views:
  scenarios:                 # recorded like the main pipeline's (generate.size, seed, water)
    tank1:
      frames: 900
    simulator:
      frames: 1000
  scenario_names: [tank1, simulator]   # the keys of `scenarios` (DVC matrices take a list)
  variants: [none, right_camera, stereo_views, oracle_views]   # the reference first
  models: [posenet_googlenet]
  seeds: [1, 2, 3]           # training seeds (the recordings are generate.seed's)
  steps: 200                 # optimisation steps of every run: about what `none` takes in
                             # train.max_epochs (tank1 18, simulator 20 batches an epoch)
  val_every: 20              # validation (and best.ckpt selection) every this many steps
  threads: 1                 # torch threads per training run (two runs side by side on a
                             # shared 2-core machine lose less to thread contention)
  target: 0.25               # the study's target: unexplored median position error lowered
                             # by this fraction against `none` (median over seeds)
