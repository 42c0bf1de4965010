# Table III: CorrI2P on 10240 points (2048 at the cpu profile) with kNN k = 8.
family: corri2p
groups: [table3, ablations]
network:
  name: corri2p_n10240
  train: {model: {point_encoder: {k_ab: 8}}}
  profiles: {paper: {num_points: 10240}, cpu: {num_points: 2048}}
