# Table I's CorrI2P (corrected) with its network trained at seed 2 (corri2p.yaml is seed 0):
# the seed spread of its row (docs/METHODS.md "Training seeds").
family: corri2p
groups: [seeds]
seed_of: corri2p
protocols: [corrected]
options: {img_sampler: score, pc_sampler: score, solver: epnp_ransac_paper}
network:
  name: corri2p_seed2
  train: {seed: 2}
