# One-cycle (warm-up then anneal); total_steps is filled from the trainer when null.
_target_: torch.optim.lr_scheduler.OneCycleLR
_partial_: true
max_lr: ${optimizer.lr}
total_steps: null
pct_start: 0.2
interval: step
