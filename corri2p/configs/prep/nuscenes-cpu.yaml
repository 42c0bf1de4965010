# Small CPU profile: the point thresholds scale with the point count (45000 / 40960 and
# 6000 / 40960 of num_points), the image with the resize factor.
dataset: nuscenes
num_points: 8192
voxel_size: 0.3
normals: false
top_crop: 100
resize: 0.1
crop_hw: [80, 160]
store_hw: [80, 160]
min_points: 9000
min_in_image: 1200
label: cpu
