# DeepI2P (3D): the frustum labels to the inverse camera projection solver, full 6-DoF; the
# suite's fast solver under both protocols (the reference solver: deepi2p_3d_reference).
family: deepi2p
pipeline: inverse_projection
groups: [table1, table4]
protocols: [corrected, official]
options: {solver: inverse_projection_3d}
