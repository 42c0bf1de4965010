# CorrI2P's network and samplers with the suite's default (fast) PnP solver: no table.
family: corri2p
options: {img_sampler: score, pc_sampler: score, solver: pnp_default}
