# CorrI2P (the paper's method): Score samplers on both sides, the paper's EPnP + RANSAC; under
# both protocols (official: corri2p.methods.corri2p.OFFICIAL).
family: corri2p
groups: [table1, table4, table5, fig7]
protocols: [corrected, official]
options: {img_sampler: score, pc_sampler: score, solver: epnp_ransac_paper}
