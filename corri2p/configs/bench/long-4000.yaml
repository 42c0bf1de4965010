# `make bench-long PRESET=long-4000`: as long-2000 with 160 epochs (4000 steps a network, about
# 75 minutes on 2 cores).
methods: [table1, table2]
dataset: synth-kitti
leaderboards: leaderboards/synth-kitti-4000steps
net:
  corri2p: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
  corri2p_desc: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
  deepi2p: {epochs: 160, lr_step_epochs: 128, val: {every_epochs: 40}}
