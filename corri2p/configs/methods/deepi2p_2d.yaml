# DeepI2P (2D): the frustum labels to the inverse camera projection solver, yaw and ground-plane
# translation only; the suite's fast solver under both protocols (the faithful reference solver
# is its own row, deepi2p_2d_reference).
family: deepi2p
pipeline: inverse_projection
groups: [table1, table4, table5]
protocols: [corrected, official]
options: {solver: inverse_projection_2d}
