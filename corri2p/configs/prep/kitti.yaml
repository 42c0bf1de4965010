# The paper's KITTI setting (official code): 40960 points, 0.1 m voxels, normals r=0.6 / 30 nn,
# images resized by 0.5 and cropped to 160x512 (random in training, centred in testing).
dataset: kitti
num_points: 40960
voxel_size: 0.1
normals: true
normal_radius: 0.6
normal_max_nn: 30
resize: 0.5
crop_hw: [160, 512]
store_hw: [184, 608]
