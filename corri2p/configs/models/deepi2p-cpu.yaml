# DeepI2P classifier at the CPU profile: the encoders of corri2p-cpu, mean attention, grid
# cells of 16x16 pixels on the 80x256 image (the paper's 32x32 cells at 160x512, scaled with
# the image: the same 5x16 = 80 classes).
name: deepi2p
image_hw: [80, 256]
feature_dim: 64
stride: 16
image_encoder: {name: resnet, layers: [2, 2, 2, 2], width: 16}
point_encoder:
  name: sonet
  num_node_a: 64
  num_node_b: 64
  node_pool_factor: 8
  k_ab: 16
  k_interp: 3
  channels: [16, 64, 128]
fusion: {mode: mean, hidden: 64}
