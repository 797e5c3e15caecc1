# Several GPUs, one or more nodes (Lightning DDP). Under SLURM use
# hydra/launcher=slurm_gpu: one task per GPU, Lightning reads the ranks from SLURM.
# In a Hydra -m sweep on one machine use strategy=ddp_spawn (Lightning PR #18175).
defaults:
  - gpu
  - _self_
devices: auto
num_nodes: 1
strategy: ddp
sync_batchnorm: true
use_distributed_sampler: true
