# DeepI2P (3D): the frustum labels to the inverse camera projection solver, full 6-DoF.
family: deepi2p
pipeline: inverse_projection
groups: [table1, table4]
options: {solver: inverse_projection_3d}
