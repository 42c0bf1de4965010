# A few minutes on one CPU core: 4096 points, batch 8, 10 epochs (of at most 25 batches each:
# CPU_BUDGET in corri2p/methods/networks.py), n = 128 samples (512 scaled by the image area).
# The learning rate stays at 1e-3 for the whole run (lr_step_epochs = epochs): the paper's
# x0.25 step scaled to every 2 of 10 epochs left lr at 6e-5 by epoch 5 and cut learning short
# (measured: /work/notes/report-cpu-training.md).
epochs: 10
batch_size: 8
lr: 1.0e-3
lr_gamma: 0.25
lr_step_epochs: 10
lr_min: 1.0e-5
num_points: 4096
num_workers: 0
loss: {num_samples: 128}
val: {every_epochs: 2, max_pairs: 16, batch_size: 4}
