# Table III: CorrI2P on 40960 points (8192 at the cpu profile) with kNN k = 32. At the paper
# profile num_points 0 is every stored point (40960), CorrI2P's own network.
family: corri2p
groups: [table3, ablations]
network:
  name: corri2p_n40960
  train: {model: {point_encoder: {k_ab: 32}}}
  profiles: {paper: {num_points: 0}, cpu: {num_points: 8192}}
