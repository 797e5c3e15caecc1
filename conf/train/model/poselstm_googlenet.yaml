# PoseLSTM as Walch et al. 2017 built it: GoogLeNet + LSTM head, with PoseNet's
# auxiliary (affine) regressors on inception 4a and 4d.
name: null                 # null: derived, posenet_ / poselstm_ / poselstm_corners_<backbone>
backbone: googlenet        # googlenet resnet18 resnet34 resnet50 mobilenet_v3_large efficientnet_b0
head: lstm                 # affine | lstm | lstm_corners
pretrained: none           # none | imagenet (torchvision weights via the torch hub cache)
weights_path: null         # a local ImageNet state dict instead of the hub cache
aux_heads: true            # PoseNet auxiliary regressors (GoogLeNet only; ignored otherwise)
aux_loss_weight: 0.3
feature_dim: 2048          # affine head: FC 2048 + ReLU + dropout
dropout: 0.5
lstm_hidden: 256           # lstm heads: hidden units per direction (lstm) or per corner scan
lstm_grid: [32, 64]        # lstm head: FC output reshaped to rows x columns
corner_channels: 256       # lstm_corners head: 1x1 conv of the feature map to this many channels (null: none)
channels_last: true
zero_init_residual: false  # ResNets: each residual branch starts at zero (ignored otherwise)
uncertainty: true          # a per-frame diagonal pose covariance too (docs/uncertainty.md)
uncertainty_layer_norm: true  # its layer reads the embedding standardised per frame
