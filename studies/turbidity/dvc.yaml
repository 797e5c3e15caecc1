# The turbidity study: does the water make pose regression harder, and does photometric
# training augmentation help? params.yaml `turbidity` names the scenario, the models, the
# waters, the seeds and the augmentations (conf/train/augmentation options); each (water, seed)
# is its own recording (textures, motion, noise, each pass's particle load) and its own
# training run of each model with each augmentation; sizes, epochs and beta are the main
# pipeline's. From the project root:
#   dvc repro studies/turbidity/dvc.yaml
# Every stage runs in the project root (wdir), so paths read like the main dvc.yaml's, and
# its src/ and conf/ deps are the main dvc.yaml's for the same verb (tests/test_dvc_deps.py
# checks both files). MLflow: one run per model x augmentation x water x seed in the
# experiment `uwpose-turbidity`.
vars:
  - ../../params.yaml

stages:
  generate:
    matrix:
      water: ${turbidity.waters}
      seed: ${turbidity.seeds}
    wdir: ../..
    cmd: >-
      uwpose generate ${turbidity.scenario} --out data/turbidity/raw/${item.water}-seed${item.seed}
      --frames ${turbidity.frames} --size ${generate.size} --seed ${item.seed}
      --water ${item.water} --water-variation ${turbidity.water_variation} --no-preview --quiet
    deps:
      - src/uwpose/synth
      - src/uwpose/generate.py
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/config.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/trajectory_io.py
      - conf/scenarios
      - conf/scenes
      # All presets, not only this recording's: every water's sensor gain is set against
      # the scenario's reference water (conf/scenarios/_base.yaml sensor.gain_reference).
      - conf/water
    outs:
      - data/turbidity/raw/${item.water}-seed${item.seed}

  ingest:
    matrix:
      water: ${turbidity.waters}
      seed: ${turbidity.seeds}
    wdir: ../..
    cmd: >-
      uwpose ingest data/turbidity/raw/${item.water}-seed${item.seed}
      --out data/turbidity/datasets/${item.water}-seed${item.seed}
    deps:
      - data/turbidity/raw/${item.water}-seed${item.seed}
      - src/uwpose/ingest
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/config.py
      - src/uwpose/dataset.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/log.py
      - src/uwpose/rosbag_io.py
      - conf/ingest
    outs:
      - data/turbidity/datasets/${item.water}-seed${item.seed}

  normalise:
    matrix:
      water: ${turbidity.waters}
      seed: ${turbidity.seeds}
    wdir: ../..
    cmd: >-
      uwpose normalise data/turbidity/datasets/${item.water}-seed${item.seed}
      --out data/turbidity/normalised/${item.water}-seed${item.seed} --size ${normalise.size}
    deps:
      - data/turbidity/datasets/${item.water}-seed${item.seed}
      - src/uwpose/normalise.py
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/dataset.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/log.py
      - src/uwpose/normalised.py
    outs:
      - data/turbidity/normalised/${item.water}-seed${item.seed}

  # The mean-pose and retrieval baselines of each recording, fitted once (dvc.yaml's
  # `baselines`): every evaluation of that recording reads them.
  baselines:
    matrix:
      water: ${turbidity.waters}
      seed: ${turbidity.seeds}
    wdir: ../..
    cmd: >-
      uwpose baselines data/turbidity/normalised/${item.water}-seed${item.seed}
      --out data/turbidity/baselines/${item.water}-seed${item.seed}
    deps:
      - data/turbidity/normalised/${item.water}-seed${item.seed}
      - src/uwpose/baselines_stage.py
      - src/uwpose/baselines.py
      - src/uwpose/baseline_format.py
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/config.py
      - src/uwpose/dataset.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/normalised.py
      - conf/baselines/default.yaml
    outs:
      - data/turbidity/baselines/${item.water}-seed${item.seed}

  # The same recording trained once per augmentation: only the training batches differ.
  train:
    matrix:
      model: ${turbidity.models}
      augmentation: ${turbidity.augmentations}
      water: ${turbidity.waters}
      seed: ${turbidity.seeds}
    wdir: ../..
    cmd: >-
      uwpose train model=${item.model} augmentation=${item.augmentation}
      data.name=${turbidity.scenario}_${item.water}
      data.root=data/turbidity/normalised/${item.water}-seed${item.seed} experiment=${train.experiment}
      data.crop=${train.crop} data.batch_size=${train.batch_size}
      trainer.max_epochs=${train.max_epochs} loss.beta=${train.beta} seed=${item.seed}
      run_dir=models/turbidity/${item.model}-${item.augmentation}-${item.water}-seed${item.seed}
      keep_last_checkpoint=false logger.experiment_name=uwpose-turbidity
    deps:
      - data/turbidity/normalised/${item.water}-seed${item.seed}
      - src/uwpose/train.py
      - src/uwpose/calibration.py
      - src/uwpose/machine.py
      - src/uwpose/rundir.py
      - src/uwpose/models
      - src/uwpose/data
      - src/uwpose/tracking.py
      - src/uwpose/hydra_callbacks.py
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/config.py
      - src/uwpose/dataset.py
      - src/uwpose/entry.py
      - src/uwpose/extras.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/log.py
      - src/uwpose/markdown.py
      - src/uwpose/checkpoint.py
      - src/uwpose/normalised.py
      - conf/train
      - conf/shared
    outs:
      - models/turbidity/${item.model}-${item.augmentation}-${item.water}-seed${item.seed}

  evaluate:
    matrix:
      model: ${turbidity.models}
      augmentation: ${turbidity.augmentations}
      water: ${turbidity.waters}
      seed: ${turbidity.seeds}
    wdir: ../..
    cmd: >-
      uwpose evaluate
      checkpoint=models/turbidity/${item.model}-${item.augmentation}-${item.water}-seed${item.seed}/best.ckpt
      data.name=${turbidity.scenario}_${item.water}
      data.root=data/turbidity/normalised/${item.water}-seed${item.seed}
      data.batch_size=${evaluate.batch_size}
      baselines.dir=data/turbidity/baselines/${item.water}-seed${item.seed}
      out_dir=reports/turbidity/eval/${item.model}-${item.augmentation}-${item.water}-seed${item.seed}
    deps:
      - models/turbidity/${item.model}-${item.augmentation}-${item.water}-seed${item.seed}
      - data/turbidity/normalised/${item.water}-seed${item.seed}
      - data/turbidity/baselines/${item.water}-seed${item.seed}
      - src/uwpose/baseline_format.py
      - src/uwpose/evaluate.py
      - src/uwpose/rundir.py
      - src/uwpose/metrics.py
      - src/uwpose/baselines.py
      - src/uwpose/plots.py
      - src/uwpose/calibration.py
      - src/uwpose/models
      - src/uwpose/data
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/config.py
      - src/uwpose/dataset.py
      - src/uwpose/entry.py
      - src/uwpose/extras.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/log.py
      - src/uwpose/checkpoint.py
      - src/uwpose/normalised.py
      - src/uwpose/trajectory_io.py
      - conf/evaluate
      - conf/baselines/default.yaml
      - conf/shared/paths
      - conf/shared/hydra/help
    outs:
      - reports/turbidity/eval/${item.model}-${item.augmentation}-${item.water}-seed${item.seed}

  # models/turbidity for each run's train_summary.json: the validation medians, on which
  # an augmentation default is chosen (the test medians only report it).
  report:
    wdir: ../..
    cmd: >-
      uwpose turbidity --params params.yaml --eval-dir reports/turbidity/eval
      --models-dir models/turbidity
      --normalised-dir data/turbidity/normalised --out reports/turbidity/turbidity.md
      --figure reports/turbidity/error_vs_turbidity.png
      --metrics-out reports/turbidity/metrics.json
    deps:
      - reports/turbidity/eval
      - models/turbidity
      - data/turbidity/normalised
      - src/uwpose/turbidity.py
      - src/uwpose/synth
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/config.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/markdown.py
      - src/uwpose/metrics.py
      - src/uwpose/plots.py
      - src/uwpose/calibration.py
      - src/uwpose/tracking.py
      # conf/water for the attenuation column; scenarios and scenes because the report
      # imports uwpose.synth (for the presets), whose modules read them.
      - conf/water
      - conf/scenarios
      - conf/scenes
    params:
      - turbidity
    outs:
      - reports/turbidity/turbidity.md:
          cache: false
      - reports/turbidity/error_vs_turbidity.png:
          cache: false
    metrics:
      - reports/turbidity/metrics.json:
          cache: false
