# DeepI2P (3D) on the official network with the faithful reference solver (see
# deepi2p_2d_reference); `make bench-reference` runs it.
family: deepi2p
pipeline: inverse_projection
groups: [table1, reference]
protocols: [official]
options: {solver: inverse_projection_3d_reference}
