# Baselines a pose regressor must beat (uwpose baselines; docs/architecture.md, Baselines).
# Computed once per dataset from its training split, on every held-out split:
#   uwpose baselines data/normalised/tank1 --out data/baselines/tank1 [--set KEY=VALUE]
# The mean pose has no settings.
nearest_neighbour:         # the pose of the most similar training image by a global descriptor
  descriptor: thumbnail    # thumbnail | hog | thumbnail+hog
  thumbnail_size: 32       # colour thumbnail side, pixels
  hog_size: 64             # grey image side the HOG is computed on, pixels
densevlad:                 # DenseVLAD retrieval (Torii et al., CVPR 2015)
  enabled: true
  vocabulary: 64           # visual words, learned by k-means on the training split
  step: 4                  # dense keypoint grid spacing, pixels of the normalised image
  bins: [4, 6, 8]          # SIFT spatial bin widths (4 x 4 bins a window), pixels: 3 scales
  sample: 30000            # training descriptors the vocabulary is learned from
  iterations: 20           # k-means iterations
  pca_dim: 128             # whitened dimensions kept (at most training images - 1)
  max_size: 128            # larger images are area-downsampled to this side first: the cost
                           # grows with the area (the demo's 64 px images are kept as they are)
  seed: 0
