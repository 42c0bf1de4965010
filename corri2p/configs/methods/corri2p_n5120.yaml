# Table III: CorrI2P on 5120 points (1024 at the cpu profile) with kNN k = 8.
family: corri2p
groups: [table3, ablations]
network:
  name: corri2p_n5120
  train: {model: {point_encoder: {k_ab: 8}}}
  profiles: {paper: {num_points: 5120}, cpu: {num_points: 1024}}
