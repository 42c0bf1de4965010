# DeepI2P (2D): the frustum labels to the inverse camera projection solver, yaw and ground-plane
# translation only. Corrected: the fast solver; official: the faithful reference solver (every
# point, 60 restarts x 500 iterations of scipy's least_squares, as DeepI2P's Ceres job).
family: deepi2p
pipeline: inverse_projection
groups: [table1, table4, table5]
protocols: [corrected, official]
options: {solver: inverse_projection_2d}
by_protocol:
  official: {options: {solver: inverse_projection_2d_reference}}
