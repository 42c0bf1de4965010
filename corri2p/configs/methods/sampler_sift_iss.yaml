# Table II: image sampler sift, point sampler iss, on the descriptors of the network trained
# with the descriptor loss only (loss.det_weight 0).
family: corri2p
groups: [table2, table5, ablations]
options: {img_sampler: sift, pc_sampler: iss}
network:
  name: corri2p_desc
  train: {loss: {det_weight: 0}}
