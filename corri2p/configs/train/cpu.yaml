# A few minutes on 2 CPU cores: 4096 points, batch 8, 10 epochs with the learning-rate step
# scaled from 5 of 25 epochs to 2 of 10, n = 128 samples (512 scaled by the image area).
epochs: 10
batch_size: 8
lr: 1.0e-3
lr_gamma: 0.25
lr_step_epochs: 2
lr_min: 1.0e-5
num_points: 4096
num_workers: 0
loss: {num_samples: 128}
val: {every_epochs: 2, max_pairs: 16, batch_size: 4}
