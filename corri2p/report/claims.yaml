# The CorrI2P paper's claims from its tables, as data: `corri2p/report/claims.py` measures each
# on every leaderboard folder, under each protocol, and writes `claims.md` / `claims.csv`.
#
# Each claim compares rows of one folder (method names; under a protocol other than
# `corrected` the row `<name>@<protocol>` where it exists, else the claim's rows are missing):
#   kind: better   row `a` above row `b` on `metric`, paired over the test pairs
#   kind: above    row `a`'s mean `metric` above `value`
# `metric` is a per-pair column of per_pair/<name>.csv: a 0/1 flag (success_5m_10deg: a
# paired bootstrap interval of the rate difference and an exact McNemar test) or a number
# (a paired bootstrap interval of the mean difference); `lower: true` where smaller is better
# (timings). Verdicts: `holds` (the 95 % interval is on the claimed side of 0, or of `value`),
# `reversed` (on the other side), `not decided at this size` (it covers it), `rows missing`.
claims:
  - {id: t1-grid, source: Table I, a: corri2p, b: grid_cls_epnp, metric: success_5m_10deg,
     text: "CorrI2P registers more pairs than Grid Cls. + EPnP"}
  - {id: t1-deepi2p-2d, source: Table I, a: corri2p, b: deepi2p_2d, metric: success_5m_10deg,
     text: "CorrI2P registers more pairs than DeepI2P (2D)"}
  - {id: t1-deepi2p-3d, source: Table I, a: corri2p, b: deepi2p_3d, metric: success_5m_10deg,
     text: "CorrI2P registers more pairs than DeepI2P (3D)"}
  - {id: t2-pc-score, source: Table II, a: sampler_score_score, b: sampler_score_random,
     metric: success_5m_10deg,
     text: "without the point-cloud score (PC Random), registration drops"}
  - {id: t2-img-score-little, source: Table II, a: sampler_random_score,
     b: sampler_score_random, metric: success_5m_10deg,
     text: "without the image score it drops less than without the point-cloud score"}
  - {id: t3-40960, source: Table III, a: corri2p_n40960, b: corri2p_n20480,
     metric: success_5m_10deg, text: "40960 points register more pairs than 20480"}
  - {id: t3-20480, source: Table III, a: corri2p_n20480, b: corri2p_n10240,
     metric: success_5m_10deg, text: "20480 points register more pairs than 10240"}
  - {id: t3-10240, source: Table III, a: corri2p_n10240, b: corri2p_n5120,
     metric: success_5m_10deg, text: "10240 points register more pairs than 5120"}
  - {id: f7-attention, source: Fig. 7a, a: corri2p_gtsel, b: corri2p_noattn,
     metric: inlier_ratio_tau1,
     text: "the attention module raises feature matching (inlier ratio at tau1 = 1 cell)"}
  - {id: t5-pc-random, source: Table V, a: corri2p, b: sampler_random_random,
     metric: overlap_pc_f2, text: "Score detects point overlap better than Random (F2)"}
  - {id: t5-pc-iss, source: Table V, a: corri2p, b: sampler_sift_iss, metric: overlap_pc_f2,
     text: "Score detects point overlap better than ISS (F2)"}
  - {id: t5-img-random, source: Table V, a: corri2p, b: sampler_random_random,
     metric: overlap_img_f2, text: "Score detects image overlap better than Random (F2)"}
  - {id: t5-img-sift, source: Table V, a: corri2p, b: sampler_sift_iss, metric: overlap_img_f2,
     text: "Score detects image overlap better than SIFT (F2)"}
  - {id: t5-pc-deepi2p, source: Table V, a: corri2p, b: deepi2p_2d, metric: overlap_pc_f2,
     text: "CorrI2P's point overlap is better than DeepI2P's (F2)"}
  - {id: t5-pc-precision, source: Table V, kind: above, a: corri2p,
     metric: overlap_pc_precision, value: 0.9,
     text: "CorrI2P's point-overlap precision is above 0.9"}
  - {id: t5-img-precision, source: Table V, kind: above, a: corri2p,
     metric: overlap_img_precision, value: 0.9,
     text: "CorrI2P's image-overlap precision is above 0.9"}
  - {id: t4-grid-infer, source: Table IV, a: grid_cls_epnp, b: corri2p, metric: time_net_s,
     lower: true, text: "Grid Cls. infers faster than CorrI2P"}
  - {id: t4-deepi2p-infer, source: Table IV, a: deepi2p_2d, b: corri2p, metric: time_net_s,
     lower: true, text: "DeepI2P infers faster than CorrI2P"}
  - {id: t4-grid-solve-corri2p, source: Table IV, a: grid_cls_epnp, b: corri2p,
     metric: time_solver_s, lower: true, text: "Grid Cls. + EPnP solves faster than CorrI2P"}
  - {id: t4-grid-solve-deepi2p-2d, source: Table IV, a: grid_cls_epnp, b: deepi2p_2d,
     metric: time_solver_s, lower: true,
     text: "Grid Cls. + EPnP solves faster than DeepI2P (2D)"}
  - {id: t4-grid-solve-deepi2p-3d, source: Table IV, a: grid_cls_epnp, b: deepi2p_3d,
     metric: time_solver_s, lower: true,
     text: "Grid Cls. + EPnP solves faster than DeepI2P (3D)"}
