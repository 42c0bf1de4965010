# The paper's nuScenes setting (official code): accumulate the sweep with sweeps at chain
# offsets +-4, +-8, +-12, 0.3 m voxels, >= 45000 points, > 6000 in the image, top 100 rows cut
# and images resized by 0.2 (900x1600 -> 160x320). No normals.
dataset: nuscenes
num_points: 81920  # stored; the networks see 40960 (2x: the official per-read subset)
voxel_size: 0.3
normals: false
top_crop: 100
resize: 0.2
crop_hw: [160, 320]
store_hw: [160, 320]
