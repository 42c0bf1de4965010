# DeepI2P (3D): the frustum labels to the inverse camera projection solver, full 6-DoF.
# Corrected: the fast solver; official: the faithful reference solver.
family: deepi2p
pipeline: inverse_projection
groups: [table1, table4]
protocols: [corrected, official]
options: {solver: inverse_projection_3d}
by_protocol:
  official: {options: {solver: inverse_projection_3d_reference}}
