# The uwpose pipeline. `dvc repro` rebuilds reports/results.md from nothing; values in
# ${...} come from params.yaml and are tracked as parameters. Stages read and write paths
# relative to the working directory (data.root, run_dir, out_dir), so `dvc exp run --temp`
# and `dvc queue start` (which run in a copy under .dvc/tmp/exps) never read the workspace.
stages:
  generate:
    foreach: ${generate.scenarios}
    do:
      cmd: >-
        uwpose generate ${key} --out data/raw/${key} --frames ${item.frames}
        --size ${generate.size} --seed ${generate.seed} --water ${generate.water}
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
        - conf/water
      outs:
        - data/raw/${key}

  ingest:
    foreach: ${generate.scenarios}
    do:
      cmd: uwpose ingest data/raw/${key} --out data/datasets/${key}
      deps:
        - data/raw/${key}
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
        - data/datasets/${key}

  # Your own recordings (params.yaml `recordings`, docs/usage.md "Your own data").
  ingest_recording:
    foreach: ${recordings}
    do:
      cmd: >-
        uwpose ingest ${item.path} --out data/datasets/${key}
        --config ${item.config} --set format=${item.format}
      deps:
        - ${item.path}
        - ${item.config}
        - src/uwpose/ingest
        - src/uwpose/__init__.py
        - src/uwpose/atomic.py
        - src/uwpose/config.py
        - src/uwpose/dataset.py
        - src/uwpose/errors.py
        - src/uwpose/geometry.py
        - src/uwpose/log.py
        - src/uwpose/rosbag_io.py
        - conf/ingest/default.yaml    # the defaults the recording's config is merged onto
      outs:
        - data/datasets/${key}

  augment:
    cmd: uwpose augment data/datasets/tank1 --out data/datasets/tank1_aug
    deps:
      - data/datasets/tank1
      - src/uwpose/augment.py
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/dataset.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
    outs:
      - data/datasets/tank1_aug

  # Novel views from stereo depth (docs/synthesize.md): not in params.yaml `datasets` by
  # default; add tank1_nvs there to normalise, train and evaluate on it.
  synthesize:
    cmd: uwpose synthesize data/datasets/tank1 --out data/datasets/tank1_nvs
    deps:
      - data/datasets/tank1
      - src/uwpose/synthesize.py
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/config.py
      - src/uwpose/dataset.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/image_quality.py
      - src/uwpose/log.py
      - conf/synthesize
    outs:
      - data/datasets/tank1_nvs

  normalise:
    foreach: ${datasets}
    do:
      cmd: uwpose normalise data/datasets/${item} --out data/normalised/${item} --size ${normalise.size}
      deps:
        - data/datasets/${item}
        - src/uwpose/normalise.py
        - src/uwpose/__init__.py
        - src/uwpose/atomic.py
        - src/uwpose/dataset.py
        - src/uwpose/errors.py
        - src/uwpose/geometry.py
        - src/uwpose/log.py
        - src/uwpose/normalised.py
      outs:
        - data/normalised/${item}

  # The baselines each model must beat (mean pose, thumbnail and DenseVLAD retrieval),
  # fitted once per dataset on its training split and answered on every held-out split;
  # every evaluation of that dataset reads them (baselines.dir).
  baselines:
    foreach: ${datasets}
    do:
      cmd: uwpose baselines data/normalised/${item} --out data/baselines/${item}
      deps:
        - data/normalised/${item}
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
        - data/baselines/${item}

  train:
    matrix:
      model: ${models}
      dataset: ${datasets}
    cmd: >-
      uwpose train model=${item.model} data.name=${item.dataset}
      data.root=data/normalised/${item.dataset} experiment=${train.experiment}
      data.crop=${train.crop} data.batch_size=${train.batch_size}
      trainer.max_epochs=${train.max_epochs} loss.beta=${train.beta} seed=${train.seed}
      run_dir=models/${item.model}-${item.dataset} keep_last_checkpoint=false
    deps: &train_deps
      - data/normalised/${item.dataset}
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
      # The train app's configs: its folder and the groups it shares with evaluate (not
      # conf/ingest, conf/scenes...: a change there must not retrain every model).
      - conf/train
      - conf/shared
    outs:
      - models/${item.model}-${item.dataset}

  # Every model again with each further seed of params.yaml train.seeds (none in the demo):
  # the report's seed spread. Same recipe and deps as `train`; only the seed differs.
  train_seed:
    matrix:
      model: ${models}
      dataset: ${datasets}
      seed: ${train.seeds}
    cmd: >-
      uwpose train model=${item.model} data.name=${item.dataset}
      data.root=data/normalised/${item.dataset} experiment=${train.experiment}
      data.crop=${train.crop} data.batch_size=${train.batch_size}
      trainer.max_epochs=${train.max_epochs} loss.beta=${train.beta} seed=${item.seed}
      run_dir=models/${item.model}-${item.dataset}-seed${item.seed} keep_last_checkpoint=false
    deps: *train_deps
    outs:
      - models/${item.model}-${item.dataset}-seed${item.seed}

  # Each model on the validation pass and both held-out passes, in one process (a Hydra
  # multirun: the imports and start-up once): the test pass (inside the training envelope)
  # into reports/eval, the unexplored pass (outside it) into reports/eval-unexplored; a
  # dataset without an unexplored pass (your own recording) gets a metrics.json there that
  # says so. The validation pass (reports/eval-val) is the fuse stage's covariance source.
  evaluate:
    matrix:
      model: ${models}
      dataset: ${datasets}
    cmd: >-
      uwpose evaluate -m checkpoint=models/${item.model}-${item.dataset}/best.ckpt
      data.name=${item.dataset} data.root=data/normalised/${item.dataset}
      data.batch_size=${evaluate.batch_size} split=val,test,unexplored
      skip_missing_split=[unexplored] baselines.dir=data/baselines/${item.dataset}
    deps:
      - models/${item.model}-${item.dataset}
      - data/normalised/${item.dataset}
      - data/baselines/${item.dataset}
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
    # File by file (not the folder) so that the figures and the CDF table are DVC plots.
    outs:
      - reports/eval/${item.model}-${item.dataset}/metrics.json
      - reports/eval/${item.model}-${item.dataset}/predictions.csv
      - reports/eval/${item.model}-${item.dataset}/true.tum
      - reports/eval/${item.model}-${item.dataset}/pred.tum
      # The predicted uncertainty against the errors (every preset predicts it).
      - reports/eval/${item.model}-${item.dataset}/calibration.csv
      - reports/eval/${item.model}-${item.dataset}/calibration.png
      - reports/eval-unexplored/${item.model}-${item.dataset}
      - reports/eval-val/${item.model}-${item.dataset}
    plots:
      - reports/eval/${item.model}-${item.dataset}/error_cdf.csv:
          template: error_cdf    # .dvc/plots/error_cdf.json: one line per predictor
          x: position_error_m
          y: fraction
          x_label: position error (m)
          y_label: fraction of test images
      - reports/eval/${item.model}-${item.dataset}/trajectory.png
      - reports/eval/${item.model}-${item.dataset}/error_cdf.png
      - reports/eval/${item.model}-${item.dataset}/error_time.png

  # Each model's poses fused with the vehicle's IMU, depth and DVL (docs/fusion.md), causally
  # as on the vehicle: the test pass into reports/fuse, the unexplored pass into
  # reports/fuse-unexplored; each pose under its predicted covariance, or the one of the
  # validation pass's residuals. A dataset without sensor tables, or a pass evaluate
  # skipped, gets a metrics.json that says fusion was skipped and why.
  fuse:
    matrix:
      model: ${models}
      dataset: ${datasets}
    cmd: >-
      uwpose fuse data/datasets/${item.dataset}
      --predictions reports/eval/${item.model}-${item.dataset}/predictions.csv
      --val-predictions reports/eval-val/${item.model}-${item.dataset}/predictions.csv
      --out reports/fuse/${item.model}-${item.dataset}
      && uwpose fuse data/datasets/${item.dataset}
      --predictions reports/eval-unexplored/${item.model}-${item.dataset}/predictions.csv
      --val-predictions reports/eval-val/${item.model}-${item.dataset}/predictions.csv
      --out reports/fuse-unexplored/${item.model}-${item.dataset}
    deps:
      - data/datasets/${item.dataset}
      - reports/eval/${item.model}-${item.dataset}/predictions.csv
      - reports/eval/${item.model}-${item.dataset}/metrics.json
      - reports/eval-unexplored/${item.model}-${item.dataset}
      - reports/eval-val/${item.model}-${item.dataset}
      - src/uwpose/fuse_stage.py
      - src/uwpose/fusion
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/calibration.py
      - src/uwpose/config.py
      - src/uwpose/dataset.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/metrics.py
      - src/uwpose/plots.py
      - src/uwpose/trajectory_io.py
      - conf/fuse/default.yaml
    outs:
      - reports/fuse/${item.model}-${item.dataset}
      - reports/fuse-unexplored/${item.model}-${item.dataset}

  # The further seeds' models on the test pass: metrics for the report's seed spread.
  evaluate_seed:
    matrix:
      model: ${models}
      dataset: ${datasets}
      seed: ${train.seeds}
    cmd: >-
      uwpose evaluate checkpoint=models/${item.model}-${item.dataset}-seed${item.seed}/best.ckpt
      data.name=${item.dataset} data.root=data/normalised/${item.dataset}
      data.batch_size=${evaluate.batch_size} baselines.dir=data/baselines/${item.dataset}
      out_dir=reports/eval/${item.model}-${item.dataset}-seed${item.seed}
    deps:
      - models/${item.model}-${item.dataset}-seed${item.seed}
      - data/normalised/${item.dataset}
      - data/baselines/${item.dataset}
      - src/uwpose/baseline_format.py
      - src/uwpose/evaluate.py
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
      - src/uwpose/rundir.py
      - conf/evaluate
      - conf/baselines/default.yaml
      - conf/shared/paths
      - conf/shared/hydra/help
    outs:
      - reports/eval/${item.model}-${item.dataset}-seed${item.seed}

  report:
    cmd: >-
      uwpose report --eval-dir reports/eval --unexplored-dir reports/eval-unexplored
      --fuse-dir reports/fuse --fuse-unexplored-dir reports/fuse-unexplored
      --normalised-dir data/normalised --params params.yaml --out reports/results.md
      --metrics-out reports/metrics.json
    deps:
      - reports/eval
      - reports/eval-unexplored
      - reports/fuse
      - reports/fuse-unexplored
      - src/uwpose/report.py
      - src/uwpose/calibration.py
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/config.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/markdown.py
      - src/uwpose/tracking.py
    params:
      - datasets
      - models
      - recordings
      - train.seed
      - train.seeds
    outs:
      - reports/results.md:
          cache: false
    metrics:
      - reports/metrics.json:
          cache: false
