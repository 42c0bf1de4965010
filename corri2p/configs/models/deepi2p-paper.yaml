# DeepI2P classifier at the paper's KITTI setting: CorrI2P's encoders (ResNet34 from scratch:
# DeepI2P's ImageNet weights are not reachable), mean attention, 32x32-pixel grid cells
# (5 x 16 = 80 classes at 160x512). ``stride`` is the grid cell size.
name: deepi2p
image_hw: [160, 512]
feature_dim: 64
stride: 32
image_encoder: {name: resnet, layers: [3, 4, 6, 3], width: 64}
point_encoder:
  name: sonet
  num_node_a: 256
  num_node_b: 256
  node_pool_factor: 8
  k_ab: 32
  k_interp: 3
  channels: [64, 256, 512]
fusion: {mode: mean, hidden: 256}
