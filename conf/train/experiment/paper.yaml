# @package _global_
# The seed paper's profile: 256 px images centre-cropped to 224, ImageNet weights,
# beta 30, dropout 0.5, on a GPU. Needs the torchvision weights in the torch hub cache
# (or model.weights_path) and a normalised directory made with `uwpose normalise --size 256`.
defaults:
  - override /trainer: gpu
  - override /scheduler: none
  - override /loss: paper    # eq. 1 on normalised positions, as the paper writes it

data:
  crop: 224
  batch_size: 64
  num_workers: 4
  pin_memory: true
  epoch: images         # the paper's augmentation: the right images are extra epoch rows
model:
  pretrained: imagenet
  dropout: 0.5
loss:
  beta: 30.0
optimizer:
  lr: 1.0e-4
  weight_decay: 5.0e-4
trainer:
  max_epochs: 300
