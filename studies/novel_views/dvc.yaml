# The novel-view study: do extra training views from outside the flown route lower the error
# on the unexplored pass? params.yaml `novel_views` names the scenarios, the variants, the
# seeds and the step budget. Per scenario one recording (the main pipeline's generate
# settings, recorded here: the main pipeline's data/ is not a dep of a study) and four
# training sets built from it:
#   none          the ingested dataset
#   right_camera  + the right camera's images (uwpose augment)
#   stereo_views  + novel views from stereo depth (uwpose synthesize; conf/synthesize)
#   oracle_views  the same rows as stereo_views, each view's image replaced by the
#                 renderer's exact image of that view (rendered at the source frame's TRUE
#                 pose composed with the view's offset; the labels stay stereo_views')
# Every variant x seed trains the same number of optimisation steps (novel_views.steps,
# validation every novel_views.val_every steps): a variant with 5x the images must not
# win by 5x the gradient steps. Each model is evaluated on the test and unexplored passes.
# From the project root:
#   dvc repro studies/novel_views/dvc.yaml
# Every stage runs in the project root (wdir), so paths read like the main dvc.yaml's, and
# its src/ and conf/ deps are the main dvc.yaml's for the same verb (tests/test_dvc_deps.py
# checks both files). MLflow: experiment `uwpose-novel-views`.
vars:
  - ../../params.yaml

stages:
  generate:
    foreach: ${novel_views.scenarios}
    do:
      wdir: ../..
      cmd: >-
        uwpose generate ${key} --out data/novel_views/raw/${key} --frames ${item.frames}
        --size ${generate.size} --seed ${generate.seed} --water ${generate.water} --quiet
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
        - data/novel_views/raw/${key}

  ingest:
    foreach: ${novel_views.scenarios}
    do:
      wdir: ../..
      cmd: uwpose ingest data/novel_views/raw/${key} --out data/novel_views/datasets/${key}-none
      deps:
        - data/novel_views/raw/${key}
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
        - data/novel_views/datasets/${key}-none

  augment:
    foreach: ${novel_views.scenarios}
    do:
      wdir: ../..
      cmd: >-
        uwpose augment data/novel_views/datasets/${key}-none
        --out data/novel_views/datasets/${key}-right_camera
      deps:
        - data/novel_views/datasets/${key}-none
        - src/uwpose/augment.py
        - src/uwpose/__init__.py
        - src/uwpose/atomic.py
        - src/uwpose/dataset.py
        - src/uwpose/errors.py
        - src/uwpose/geometry.py
      outs:
        - data/novel_views/datasets/${key}-right_camera

  # --recording: nvs_true_poses.csv, each view at its source frame's true pose * offset.
  synthesize:
    foreach: ${novel_views.scenarios}
    do:
      wdir: ../..
      cmd: >-
        uwpose synthesize data/novel_views/datasets/${key}-none
        --out data/novel_views/datasets/${key}-stereo_views
        --recording data/novel_views/raw/${key}
      deps:
        - data/novel_views/datasets/${key}-none
        - data/novel_views/raw/${key}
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
        - data/novel_views/datasets/${key}-stereo_views

  # The renderer's exact images of those views, in the recording's scene and waters.
  oracle_render:
    foreach: ${novel_views.scenarios}
    do:
      wdir: ../..
      cmd: >-
        uwpose generate ${key} --poses data/novel_views/datasets/${key}-stereo_views/nvs_true_poses.csv
        --out data/novel_views/oracle/${key} --frames ${item.frames}
        --size ${generate.size} --seed ${generate.seed} --water ${generate.water} --quiet
      deps:
        - data/novel_views/datasets/${key}-stereo_views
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
        - data/novel_views/oracle/${key}

  oracle_views:
    foreach: ${novel_views.scenarios}
    do:
      wdir: ../..
      cmd: >-
        uwpose synthesize data/novel_views/datasets/${key}-stereo_views
        --out data/novel_views/datasets/${key}-oracle_views
        --oracle-images data/novel_views/oracle/${key} --name ${key}-oracle_views
      deps:
        - data/novel_views/datasets/${key}-stereo_views
        - data/novel_views/oracle/${key}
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
        - data/novel_views/datasets/${key}-oracle_views

  normalise:
    matrix:
      scenario: ${novel_views.scenario_names}
      variant: ${novel_views.variants}
    wdir: ../..
    cmd: >-
      uwpose normalise data/novel_views/datasets/${item.scenario}-${item.variant}
      --out data/novel_views/normalised/${item.scenario}-${item.variant} --size ${normalise.size}
    deps:
      - data/novel_views/datasets/${item.scenario}-${item.variant}
      - src/uwpose/normalise.py
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/dataset.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/log.py
      - src/uwpose/normalised.py
    outs:
      - data/novel_views/normalised/${item.scenario}-${item.variant}

  # The same budget for every variant: max_steps optimisation steps (the one-cycle schedule
  # spans them), validation every val_every steps whatever the epoch length (an epoch of
  # stereo_views is about five of none's: data.epoch frames counts each view as a frame).
  train:
    matrix:
      model: ${novel_views.models}
      scenario: ${novel_views.scenario_names}
      variant: ${novel_views.variants}
      seed: ${novel_views.seeds}
    wdir: ../..
    cmd: >-
      uwpose train model=${item.model} data.name=${item.scenario}_${item.variant}
      data.root=data/novel_views/normalised/${item.scenario}-${item.variant}
      experiment=${train.experiment} data.crop=${train.crop} data.batch_size=${train.batch_size}
      trainer.max_epochs=-1 +trainer.max_steps=${novel_views.steps}
      trainer.check_val_every_n_epoch=null +trainer.val_check_interval=${novel_views.val_every}
      loss.beta=${train.beta} seed=${item.seed} threads=${novel_views.threads}
      run_dir=models/novel_views/${item.model}-${item.scenario}-${item.variant}-seed${item.seed}
      keep_last_checkpoint=false logger.experiment_name=uwpose-novel-views
      logger.log_checkpoint=false
    deps:
      - data/novel_views/normalised/${item.scenario}-${item.variant}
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
      - models/novel_views/${item.model}-${item.scenario}-${item.variant}-seed${item.seed}

  # Both held-out passes in one process (the main dvc.yaml's evaluate): the test pass into
  # reports/novel_views/eval/seed<N>/, the unexplored pass into eval-unexplored/seed<N>/,
  # each <model>-<scenario>_<variant>. No baselines (the report compares variants).
  evaluate:
    matrix:
      model: ${novel_views.models}
      scenario: ${novel_views.scenario_names}
      variant: ${novel_views.variants}
      seed: ${novel_views.seeds}
    wdir: ../..
    cmd: >-
      uwpose evaluate -m
      checkpoint=models/novel_views/${item.model}-${item.scenario}-${item.variant}-seed${item.seed}/best.ckpt
      data.name=${item.scenario}_${item.variant}
      data.root=data/novel_views/normalised/${item.scenario}-${item.variant}
      data.batch_size=${evaluate.batch_size} split=test,unexplored baselines.enabled=false
      out_dirs.test=reports/novel_views/eval/seed${item.seed}
      out_dirs.unexplored=reports/novel_views/eval-unexplored/seed${item.seed}
    deps:
      - models/novel_views/${item.model}-${item.scenario}-${item.variant}-seed${item.seed}
      - data/novel_views/normalised/${item.scenario}-${item.variant}
      - src/uwpose/baseline_format.py
      - src/uwpose/evaluate.py
      - src/uwpose/rundir.py
      - src/uwpose/metrics.py
      - src/uwpose/baselines.py
      - src/uwpose/plots.py
      - src/uwpose/models
      - src/uwpose/data
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/calibration.py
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
      - reports/novel_views/eval/seed${item.seed}/${item.model}-${item.scenario}_${item.variant}
      - reports/novel_views/eval-unexplored/seed${item.seed}/${item.model}-${item.scenario}_${item.variant}

  # The table (median over seeds, min-max, change against `none`, the 25 % target) and the
  # distances of each held-out pass to the nearest training pose of each variant.
  report:
    wdir: ../..
    cmd: >-
      uwpose novel_views --params params.yaml --eval-dir reports/novel_views/eval
      --unexplored-dir reports/novel_views/eval-unexplored --models-dir models/novel_views
      --datasets-dir data/novel_views/datasets --out reports/novel_views/novel_views.md
      --figure reports/novel_views/nearest_training_pose.png
      --metrics-out reports/novel_views/metrics.json
    deps:
      - reports/novel_views/eval
      - reports/novel_views/eval-unexplored
      - models/novel_views
      - data/novel_views/datasets
      - src/uwpose/novel_views.py
      - src/uwpose/__init__.py
      - src/uwpose/atomic.py
      - src/uwpose/calibration.py
      - src/uwpose/config.py
      - src/uwpose/dataset.py
      - src/uwpose/errors.py
      - src/uwpose/geometry.py
      - src/uwpose/markdown.py
      - src/uwpose/metrics.py
      - src/uwpose/plots.py
      - src/uwpose/tracking.py
    params:
      - novel_views
    outs:
      - reports/novel_views/novel_views.md:
          cache: false
      - reports/novel_views/nearest_training_pose.png:
          cache: false
    metrics:
      - reports/novel_views/metrics.json:
          cache: false
