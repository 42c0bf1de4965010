# Table II: image sampler sift, point sampler score, on the descriptors of the network trained
# with the descriptor loss only (loss.det_weight 0); the Score samplers use CorrI2P's overlap scores.
family: corri2p
groups: [table2, ablations]
options: {img_sampler: sift, pc_sampler: score}
network:
  name: corri2p_desc
  train: {loss: {det_weight: 0}}
score_network: {name: corri2p}
