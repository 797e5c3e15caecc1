# Trials as separate local processes (hydra-submitit-launcher's submitit_local): the
# same code path as SLURM on one machine. SQLite allows one writer: point parallel
# trials at an `mlflow server` (logger.tracking_uri=http://...) or keep jobs few.
defaults:
  - submitit_local
  - _self_
timeout_min: 120
gpus_per_node: 0
tasks_per_node: 1
cpus_per_task: 2
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
