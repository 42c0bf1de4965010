# `make bench-long`: Tables I and II on synthetic KITTI with the networks they need trained 8x
# longer than `make bench`: 80 epochs of 25 steps of 8 (2000 steps) at a constant lr; DeepI2P
# halves it at 80 % of the run, as at epoch 20 of the paper's 25. Registration emerges there
# (leaderboards/perf/curve.md). About 47 minutes on 2 cores under the corrected protocol alone
# (measured before the official protocol existed); both protocols (the default) train the
# official corri2p and deepi2p networks too (not yet measured: about 1.6x); `protocols=[corrected]`
# runs the former set.
methods: [table1, table2]
dataset: synth-kitti
leaderboards: leaderboards/synth-kitti-2000steps
net:
  corri2p: {epochs: 80, lr_step_epochs: 80, val: {every_epochs: 20}}
  corri2p_desc: {epochs: 80, lr_step_epochs: 80, val: {every_epochs: 20}}
  deepi2p: {epochs: 80, lr_step_epochs: 64, val: {every_epochs: 20}}
