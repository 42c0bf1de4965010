# Table III: CorrI2P on 40960 points (8192 at the cpu profile) with kNN k = 32. At the paper
# profile this is CorrI2P's own network.
family: corri2p
groups: [table3, ablations]
network:
  name: corri2p_n40960
  train: {model: {point_encoder: {k_ab: 32}}}
  profiles: {paper: {num_points: 40960}, cpu: {num_points: 8192}}
