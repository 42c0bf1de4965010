# `make bench` on synthetic nuScenes: Table I at the cpu profile.
methods: [table1]
dataset: synth-nuscenes
