# Table II: image sampler random, point sampler random, on the descriptors of the network trained
# with the descriptor loss only (loss.det_weight 0).
family: corri2p
groups: [table2, table5, ablations]
options: {img_sampler: random, pc_sampler: random}
network:
  name: corri2p_desc
  train: {loss: {det_weight: 0}}
