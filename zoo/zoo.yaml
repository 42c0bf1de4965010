# The network zoo's spec: which bench presets' networks `make zoo` trains, and how long.
# `make bench` uses an entry of zoo/<dataset>/<profile>/ only when its config, data fingerprint
# and network code version match what the run would train (corri2p/bench/netzoo.py); a network
# without a matching entry is trained by the run at the bench's own budget, which it says.
#
# Per dataset: `bench`, the bench preset whose networks the zoo holds, and per profile a layer
# over the training config of `<network>@<protocol>`. A network the layer does not name is
# trained at the bench's budget (the cpu profile: 10 epochs of 25 steps, 250 steps).
datasets:
  synth-kitti:
    bench: default
    profiles:
      cpu:
        # Table I's networks under the corrected protocol: 160 epochs of 25 steps of 8 (4000
        # steps) at a constant lr (DeepI2P halves it at 80 %), as `make bench-long
        # PRESET=long-4000`; registration emerges near 1000 steps (leaderboards/perf/curve.md)
        corri2p@corrected: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
        deepi2p@corrected: {epochs: 160, lr_step_epochs: 128, val: {every_epochs: 40}}
        # Table I's official rows, at the same budget and schedule (the cpu profile's constant lr
        # replaces the paper's x0.25 step under both protocols: configs/train/cpu.yaml)
        corri2p@official: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
        deepi2p@official: {epochs: 160, lr_step_epochs: 128, val: {every_epochs: 40}}
        # Table II's samplers: CorrI2P's descriptor network (Random/SIFT/ISS pick the points
        # from it; Score uses its score head)
        corri2p_desc@corrected: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
        # Table I's corrected networks at training seeds 1 and 2 (seed 0: corri2p, deepi2p above),
        # same budget and schedule: the seed spread of their rows
        corri2p_seed1@corrected: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
        corri2p_seed2@corrected: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
        deepi2p_seed1@corrected: {epochs: 160, lr_step_epochs: 128, val: {every_epochs: 40}}
        deepi2p_seed2@corrected: {epochs: 160, lr_step_epochs: 128, val: {every_epochs: 40}}
        # Table III's density networks and Fig. 7a's network without attention, at the same
        # budget and schedule (the cpu profile's points: 1024 / 2048 / 4096 / 8192; 4096 is
        # CorrI2P's default: corri2p_n20480's entry holds corri2p's network, docs/ZOO.md)
        corri2p_n5120@corrected: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
        corri2p_n10240@corrected: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
        corri2p_noattn@corrected: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
        corri2p_n20480@corrected: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
        corri2p_n40960@corrected: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
  synth-nuscenes:
    bench: nuscenes
    profiles:
      cpu:
        # Table I's nuScenes rows under both protocols, at synthetic KITTI's budget and schedule
        corri2p@corrected: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
        deepi2p@corrected: {epochs: 160, lr_step_epochs: 128, val: {every_epochs: 40}}
        corri2p@official: {epochs: 160, lr_step_epochs: 160, val: {every_epochs: 40}}
        deepi2p@official: {epochs: 160, lr_step_epochs: 128, val: {every_epochs: 40}}
