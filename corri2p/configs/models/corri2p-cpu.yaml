# CorrI2P scaled for a 2-core CPU run on the embedded synthetic data (80x256 images, 4096 of
# the 8192 stored points): ResNet18 depth at 1/4 width, 64 + 64 nodes, k = 16, channels
# 16/64/128. Same layout and losses as the paper profile.
name: corri2p
image_hw: [80, 256]
feature_dim: 64
stride: 4
image_encoder: {name: resnet, layers: [2, 2, 2, 2], width: 16}
point_encoder:
  name: sonet
  num_node_a: 64
  num_node_b: 64
  node_pool_factor: 8
  k_ab: 16
  k_interp: 3
  channels: [16, 64, 128]
fusion: {mode: softmax, hidden: 64}
