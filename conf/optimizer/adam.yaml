# torch.optim.Adam; biases, norm layers and learned loss weights get no weight decay.
_target_: torch.optim.Adam
_partial_: true
lr: 1.0e-3
weight_decay: 0.0
