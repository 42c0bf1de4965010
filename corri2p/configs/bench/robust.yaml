# `make bench-robust`: Table I's methods under both protocols, with the zoo's networks, on the
# clean synthetic KITTI test set and on every derived test set (12 corruptions x 3 severities;
# docs/ROBUSTNESS.md); writes leaderboards/synth-kitti/robustness.{csv,md} and robust/<set>/.
methods: [table1]
dataset: synth-kitti
robust: [all]
