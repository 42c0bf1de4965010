# Small CPU profile for the embedded synthetic data: a quarter-resolution image and 8192
# points (the density ablation subsamples 1024 / 2048 / 4096 / 8192 of them).
dataset: kitti
num_points: 8192
voxel_size: 0.2
normal_radius: 0.8
resize: 0.25
crop_hw: [80, 256]
store_hw: [88, 296]
label: cpu
