# @package data.augmentation
# Photometric augmentation of training batches (never validation, test or prediction):
# the appearance of water and light varies per image, the geometry never (a flip or crop
# would move the camera without moving its label). Each op: p, the probability that an
# image gets it, and [min, max] ranges drawn uniformly per image; null turns an op off.
# Applied in this order, on the [0, 1] scale, then rounded back to uint8.
#   uwpose train augmentation=photometric data.augmentation.noise.p=0.8
enabled: true
colour:         # per-channel gain (RGB): red is absorbed first in water (metres of path),
  p: 0.5        # so a longer or shorter path mostly takes or gives back red
  red: [0.8, 1.05]
  green: [0.9, 1.1]
  blue: [0.9, 1.15]
haze:           # blend toward a veiling light: x (1 - t) + veil t
  p: 0.5
  strength: [0.0, 0.3]          # t at the image top; 0.3 still leaves texture to see
  gradient: [0.0, 1.0]          # 0: uniform; 1: t falls to 0 at the bottom row (the top
                                # of a forward view is the farthest water)
  colour: [0.25, 0.45, 0.45]    # RGB: a bluish-green water colour (red absorbed)
  mean_weight: [0.0, 0.5]       # veil = (1 - w) colour + w the image's own mean colour
blur:           # Gaussian, sigma in px: forward scatter and a slightly soft focus
  p: 0.3
  sigma: [0.0, 1.0]
brightness:     # exposure gain, +-30 %
  p: 0.8
  factor: [0.7, 1.3]
contrast:       # deviation from the image's grey mean scaled, +-30 %
  p: 0.8
  factor: [0.7, 1.3]
noise:          # additive Gaussian sensor noise, sigma on the [0, 1] scale (0.02 ~ 5 of 255)
  p: 0.5
  sigma: [0.0, 0.02]
