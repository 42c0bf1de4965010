# Fig. 7a: CorrI2P's descriptors matched on the ground-truth overlap (an oracle), compared by
# feature-matching recall with the network trained without attention.
family: corri2p
groups: [fig7, ablations]
options: {img_sampler: gt, pc_sampler: gt}
