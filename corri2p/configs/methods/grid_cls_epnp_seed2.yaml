# Table I's Grid Cls. + EPnP (corrected) with DeepI2P's network trained at seed 2 (grid_cls_epnp.yaml is seed
# 0): the seed spread of its row (docs/METHODS.md "Training seeds").
family: deepi2p
pipeline: grid_cls
groups: [seeds]
seed_of: grid_cls_epnp
protocols: [corrected]
network:
  name: deepi2p_seed2
  train: {seed: 2}
