# Fig. 7a: CorrI2P without the cross-attention fusion (and without the detector loss, whose
# scores the oracle samplers do not use), matched on the ground-truth overlap.
family: corri2p
groups: [fig7, ablations]
options: {img_sampler: gt, pc_sampler: gt}
network:
  name: corri2p_noattn
  train: {model: {fusion: {mode: none}}, loss: {det_weight: 0}}
