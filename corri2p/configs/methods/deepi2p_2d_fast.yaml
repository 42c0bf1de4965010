# DeepI2P (2D) on the official network with the suite's fast inverse projection solver instead
# of the reference one: the official row's solver effect alone.
family: deepi2p
pipeline: inverse_projection
groups: [table1]
protocols: [official]
options: {solver: inverse_projection_2d}
