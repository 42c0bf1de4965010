# The shipped methods as the leaderboards print them: each method's label, its row keys in the
# paper's tables (rows), and the CorrI2P paper's reported numbers (paper), per dataset:
# (mean, std) RTE m / RRE deg for Tables I-III; Table IV's size, FLOPs, memory and timings;
# Table V's (recall, precision, F2). Read by the reporting layer only: editing a number or a
# label here never re-runs a prediction. Methods appear in the tables in this order (the
# paper's); a method not listed here (one of your own, or a submission) follows, with its
# config's or --name's label.
corri2p:
  label: CorrI2P
  rows:
    table5:
      img: CorrI2P
      pc: CorrI2P
  paper:
    kitti:
      rte: [0.74, 0.65]
      rre: [2.07, 1.64]
      table4:
        size_mb: 141.07
        gflops: 30.84
        gpu_memory_gb: 2.88
        infer_ms: 13.75
        pose_s: 2.97
      table5:
        img: [0.783, 0.903, 0.838]
        pc: [0.975, 0.911, 0.941]
    nuscenes:
      rte: [1.83, 1.06]
      rre: [2.65, 1.93]
grid_cls_epnp:
  label: Grid Cls. + EPnP
  paper:
    kitti:
      rte: [1.07, 0.61]
      rre: [6.48, 1.66]
      table4:
        size_mb: 100.75
        gflops: 20.75
        gpu_memory_gb: 2.39
        infer_ms: 11.2
        pose_s: 0.04
    nuscenes:
      rte: [2.35, 1.12]
      rre: [7.2, 1.65]
deepi2p_3d:
  label: DeepI2P (3D)
  paper:
    kitti:
      rte: [1.27, 0.8]
      rre: [6.26, 2.29]
      table4:
        size_mb: 100.12
        gflops: 13.99
        gpu_memory_gb: 2.01
        infer_ms: 7.55
        pose_s: 16.58
    nuscenes:
      rte: [2.0, 1.08]
      rre: [7.18, 1.92]
deepi2p_2d:
  label: DeepI2P (2D)
  rows:
    table5:
      pc: DeepI2P
  paper:
    kitti:
      rte: [1.46, 0.96]
      rre: [4.27, 2.74]
      table4:
        size_mb: 100.12
        gflops: 13.99
        gpu_memory_gb: 2.01
        infer_ms: 7.58
        pose_s: 9.38
      table5:
        pc: [0.935, 0.946, 0.938]
    nuscenes:
      rte: [2.19, 1.16]
      rre: [3.54, 2.51]
deepi2p_3d_reference:
  label: DeepI2P (3D), reference solver
deepi2p_2d_reference:
  label: DeepI2P (2D), reference solver
sampler_random_random:
  label: IMG Random / PC Random
  rows:
    table2:
      img: Random
      pc: Random
    table5:
      img: Random
      pc: Random
  paper:
    kitti:
      table2:
        rte: [1.57, 1.01]
        rre: [3.53, 2.22]
      table5:
        img: [0.329, 0.599, 0.424]
        pc: [0.199, 0.196, 0.197]
sampler_random_score:
  label: IMG Random / PC Score
  rows:
    table2:
      img: Random
      pc: Score
  paper:
    kitti:
      table2:
        rte: [0.94, 0.71]
        rre: [3.06, 1.85]
sampler_score_random:
  label: IMG Score / PC Random
  rows:
    table2:
      img: Score
      pc: Random
  paper:
    kitti:
      table2:
        rte: [1.79, 1.14]
        rre: [3.67, 2.19]
sampler_score_iss:
  label: IMG Score / PC ISS
  rows:
    table2:
      img: Score
      pc: ISS
  paper:
    kitti:
      table2:
        rte: [1.67, 1.08]
        rre: [3.4, 2.12]
sampler_sift_score:
  label: IMG SIFT / PC Score
  rows:
    table2:
      img: SIFT
      pc: Score
  paper:
    kitti:
      table2:
        rte: [0.94, 0.71]
        rre: [2.89, 1.88]
sampler_sift_iss:
  label: IMG SIFT / PC ISS
  rows:
    table2:
      img: SIFT
      pc: ISS
    table5:
      img: SIFT
      pc: ISS
  paper:
    kitti:
      table2:
        rte: [1.91, 1.15]
        rre: [4.13, 2.25]
      table5:
        img: [0.091, 0.585, 0.156]
        pc: [0.044, 0.268, 0.076]
sampler_score_score:
  label: IMG Score / PC Score
  rows:
    table2:
      img: Score
      pc: Score
  paper:
    kitti:
      table2:
        rte: [0.74, 0.65]
        rre: [2.07, 1.64]
corri2p_n5120:
  label: CorrI2P, 5120 points
  rows:
    table3:
      paper_points: 5120
      k: 8
  paper:
    kitti:
      table3:
        rte: [1.19, 0.87]
        rre: [2.72, 1.91]
corri2p_n10240:
  label: CorrI2P, 10240 points
  rows:
    table3:
      paper_points: 10240
      k: 8
  paper:
    kitti:
      table3:
        rte: [1.08, 0.83]
        rre: [2.59, 1.91]
corri2p_n20480:
  label: CorrI2P, 20480 points
  rows:
    table3:
      paper_points: 20480
      k: 16
  paper:
    kitti:
      table3:
        rte: [0.93, 0.77]
        rre: [2.26, 1.77]
corri2p_n40960:
  label: CorrI2P, 40960 points
  rows:
    table3:
      paper_points: 40960
      k: 32
  paper:
    kitti:
      table3:
        rte: [0.74, 0.65]
        rre: [2.07, 1.64]
corri2p_gtsel:
  label: CorrI2P (GT overlap)
corri2p_noattn:
  label: CorrI2P w/o attention (GT overlap)
corri2p_fastpnp:
  label: CorrI2P (pnp_default)
# Table I's corrected rows with their networks trained at other seeds (seeds.md; no paper
# numbers: the paper reports one training run)
corri2p_seed1: {label: CorrI2P (seed 1)}
corri2p_seed2: {label: CorrI2P (seed 2)}
grid_cls_epnp_seed1: {label: Grid Cls. + EPnP (seed 1)}
grid_cls_epnp_seed2: {label: Grid Cls. + EPnP (seed 2)}
deepi2p_3d_seed1: {label: DeepI2P (3D) (seed 1)}
deepi2p_3d_seed2: {label: DeepI2P (3D) (seed 2)}
deepi2p_2d_seed1: {label: DeepI2P (2D) (seed 1)}
deepi2p_2d_seed2: {label: DeepI2P (2D) (seed 2)}
