# CorrI2P at the paper's KITTI setting (official code layout): ResNet34 from scratch, SO-Net
# with 256 + 256 FPS nodes (each from 2048 random points), kNN k = 32, channels 64/256/512,
# softmax cross-attention, 64-d descriptors (official code; the paper text says c = 128).
name: corri2p
image_hw: [160, 512]
feature_dim: 64
stride: 4
image_encoder: {name: resnet, layers: [3, 4, 6, 3], width: 64}
point_encoder:
  name: sonet
  num_node_a: 256
  num_node_b: 256
  node_pool_factor: 8
  k_ab: 32
  k_interp: 3
  channels: [64, 256, 512]
fusion: {mode: softmax, hidden: 256}
