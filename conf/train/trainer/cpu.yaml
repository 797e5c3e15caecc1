# One CPU process. precision auto: bf16-mixed where the CPU has AVX-512-BF16 or AMX
# (about 2x faster here), else 32-true.
_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
strategy: auto           # ddp_spawn with devices: 2 runs DDP on CPU processes (gloo)
sync_batchnorm: false
precision: auto
max_epochs: 30
gradient_clip_val: 5.0
deterministic: false       # true: deterministic algorithms (exact resume, slower on GPU)
benchmark: false
log_every_n_steps: 10
check_val_every_n_epoch: 1
num_sanity_val_steps: 0
enable_model_summary: false
# Checkpoints streamed by torch.save into a temporary file beside the target, then
# renamed (Lightning's default copies each 150-330 MB last.ckpt in memory twice).
plugins:
  - _target_: uwpose.models.checkpoint_io.AtomicCheckpointIO
