# DeepI2P (2D) on the official network with the faithful reference solver: every point, 60
# restarts x 500 iterations of scipy's least_squares (Cauchy loss 1, the t bounds), as
# DeepI2P's Ceres job. About 5 s a pair on one core at the cpu profile with the zoo's network (up to 24 s), so `make bench`
# leaves it out; `make bench-reference` runs it (docs/METHODS.md "Two protocols").
family: deepi2p
pipeline: inverse_projection
groups: [table1, reference]
protocols: [official]
options: {solver: inverse_projection_2d_reference}
