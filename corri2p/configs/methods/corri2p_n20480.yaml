# Table III: CorrI2P on 20480 points (4096 at the cpu profile) with kNN k = 16. At the cpu
# profile this is CorrI2P's own network (one training run serves both).
family: corri2p
groups: [table3, ablations]
network:
  name: corri2p_n20480
  train: {model: {point_encoder: {k_ab: 16}}}
  profiles: {paper: {num_points: 20480}, cpu: {num_points: 4096}}
