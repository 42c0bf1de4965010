# `make bench` on synthetic KITTI: every method at the cpu profile (BenchConf's defaults).
methods: [all]
dataset: synth-kitti
