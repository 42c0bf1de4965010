# Table I's DeepI2P (3D) (corrected) with DeepI2P's network trained at seed 1 (deepi2p_3d.yaml is seed
# 0): the seed spread of its row (docs/METHODS.md "Training seeds").
family: deepi2p
pipeline: inverse_projection
options: {solver: inverse_projection_3d}
groups: [seeds]
seed_of: deepi2p_3d
protocols: [corrected]
network:
  name: deepi2p_seed1
  train: {seed: 1}
