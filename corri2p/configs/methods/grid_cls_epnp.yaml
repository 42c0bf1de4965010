# Grid Cls. + EPnP (DeepI2P's classifier): grid cell centres of the in-frustum points, EPnP +
# RANSAC (500 iterations, 0.6 cell).
family: deepi2p
pipeline: grid_cls
groups: [table1, table4]
