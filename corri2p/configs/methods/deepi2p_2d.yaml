# DeepI2P (2D): the frustum labels to the inverse camera projection solver, yaw and ground-plane
# translation only.
family: deepi2p
pipeline: inverse_projection
groups: [table1, table4, table5]
options: {solver: inverse_projection_2d}
