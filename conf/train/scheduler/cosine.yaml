# Cosine decay over the whole run; T_max is filled from the trainer when null.
_target_: torch.optim.lr_scheduler.CosineAnnealingLR
_partial_: true
T_max: null
eta_min: 0.0
interval: step       # step | epoch (how often Lightning steps it)
