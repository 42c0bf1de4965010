# A few minutes on one CPU core: 4096 points, batch 8, 10 epochs of at most 25 batches (250
# steps), one torch thread (two OpenMP threads on 2 shared cores were 5x slower). The family
# adds its own (CorrI2P: n = 128 loss samples, 512 scaled by the image area). The learning rate stays at 1e-3 for the whole run
# (lr_step_epochs = epochs): the paper's x0.25 step scaled to every 2 of 10 epochs left lr at
# 6e-5 by epoch 5 and cut learning short (measured in cpu-profile training runs; docs/ZOO.md).
epochs: 10
batch_size: 8
lr_step_epochs: 10
max_steps_per_epoch: 25
threads: 1
num_points: 4096
num_workers: 0
val: {every_epochs: 5, max_pairs: 8, batch_size: 4}
