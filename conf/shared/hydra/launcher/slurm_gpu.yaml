# SLURM via hydra-submitit-launcher: one task per GPU so Lightning's SLURM environment
# assigns the DDP ranks; combine with trainer=ddp trainer.devices=${hydra.launcher.gpus_per_node}.
#   uwpose train -m hydra/launcher=slurm_gpu trainer=ddp model.backbone=googlenet,resnet50
defaults:
  - submitit_slurm
  - _self_
timeout_min: 240
nodes: 1
gpus_per_node: 4
tasks_per_node: ${hydra.launcher.gpus_per_node}
cpus_per_task: 8
mem_gb: 64
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
