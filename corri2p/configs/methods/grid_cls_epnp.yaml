# Grid Cls. + EPnP (DeepI2P's classifier): the grid cells of the in-frustum points, EPnP +
# RANSAC (500 iterations, 0.6 cell); under both protocols (official: cell corners with K / s,
# the identity for a rejected pose, DeepI2P's own network setting).
family: deepi2p
pipeline: grid_cls
groups: [table1, table4]
protocols: [corrected, official]
