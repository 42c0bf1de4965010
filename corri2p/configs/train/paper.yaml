# Paper / official code: 25 epochs, batch 24, Adam 1e-3 x0.25 every 5 epochs (floor 1e-5),
# colour jitter, n = 512 samples of each kind per pair, all 40960 points.
epochs: 25
batch_size: 24
lr: 1.0e-3
lr_gamma: 0.25
lr_step_epochs: 5
lr_min: 1.0e-5
num_points: 0
num_workers: 4
loss: {num_samples: 512}
val: {every_epochs: 1, max_pairs: 256, batch_size: 8}
