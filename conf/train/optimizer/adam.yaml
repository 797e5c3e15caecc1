# torch.optim.Adam; biases, norm layers and learned loss weights get no weight decay.
_target_: torch.optim.Adam
_partial_: true
lr: 1.0e-3
# One vectorised kernel per tensor (CPU and CUDA). torch's CPU default loops over the
# ~190 tensors in Python: 48 ms CPU per posenet_googlenet step (fused 11 ms), a quarter of
# a 56 px, batch 32 step on one thread. Gradient clipping still applies (PoseRegressor).
fused: true
weight_decay: 0.0
