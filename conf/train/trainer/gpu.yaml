# One GPU. precision auto: bf16-mixed where the GPU supports bf16, else 16-mixed.
defaults:
  - cpu
  - _self_
accelerator: gpu
benchmark: true
