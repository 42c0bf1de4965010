# `make bench-reference`: DeepI2P (2D, 3D) on the official network with the fast solver and with
# the faithful reference solver (every point, 60 restarts x 500 iterations), on the same first
# 40 synthetic KITTI test pairs: the solver's share of the official DeepI2P rows. The networks
# are `make bench`'s (cached); the reference solver takes about 5 s (2D) and 35 s (3D) a pair on average, up to 160 s on one core.
methods: [deepi2p_2d, deepi2p_3d, reference]
protocols: [official]
dataset: synth-kitti
max_test_pairs: 40
leaderboards: leaderboards/synth-kitti-reference
