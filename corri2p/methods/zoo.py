"""The registered methods of the paper (Tables I-V, Fig. 7) with the paper's reported numbers.

``register_zoo()`` (called on import of :mod:`corri2p.methods`) adds them; docs/METHODS.md
explains each one and the interpretation choices.
"""

from __future__ import annotations

from .networks import DENSITY, density_key
from .registry import register_method_spec
from .spec import MethodSpec

__all__ = ["register_zoo", "SAMPLER_ROWS", "PAPER"]

# paper numbers: (mean, std) RTE m / RRE deg; Table V (recall, precision, F2)
PAPER = {
    "table1": {
        "kitti": {"grid_cls_epnp": ((1.07, 0.61), (6.48, 1.66)),
                  "deepi2p_3d": ((1.27, 0.80), (6.26, 2.29)),
                  "deepi2p_2d": ((1.46, 0.96), (4.27, 2.74)),
                  "corri2p": ((0.74, 0.65), (2.07, 1.64))},
        "nuscenes": {"grid_cls_epnp": ((2.35, 1.12), (7.20, 1.65)),
                     "deepi2p_3d": ((2.00, 1.08), (7.18, 1.92)),
                     "deepi2p_2d": ((2.19, 1.16), (3.54, 2.51)),
                     "corri2p": ((1.83, 1.06), (2.65, 1.93))},
    },
    "table2": {("random", "random"): ((1.57, 1.01), (3.53, 2.22)),
               ("random", "score"): ((0.94, 0.71), (3.06, 1.85)),
               ("score", "random"): ((1.79, 1.14), (3.67, 2.19)),
               ("score", "iss"): ((1.67, 1.08), (3.40, 2.12)),
               ("sift", "score"): ((0.94, 0.71), (2.89, 1.88)),
               ("sift", "iss"): ((1.91, 1.15), (4.13, 2.25)),
               ("score", "score"): ((0.74, 0.65), (2.07, 1.64))},
    "table3": {5120: ((1.19, 0.87), (2.72, 1.91)), 10240: ((1.08, 0.83), (2.59, 1.91)),
               20480: ((0.93, 0.77), (2.26, 1.77)), 40960: ((0.74, 0.65), (2.07, 1.64))},
    "table4": {"grid_cls_epnp": {"size_mb": 100.75, "gflops": 20.75, "gpu_memory_gb": 2.39,
                                 "infer_ms": 11.20, "pose_s": 0.04},
               "deepi2p_3d": {"size_mb": 100.12, "gflops": 13.99, "gpu_memory_gb": 2.01,
                              "infer_ms": 7.55, "pose_s": 16.58},
               "deepi2p_2d": {"size_mb": 100.12, "gflops": 13.99, "gpu_memory_gb": 2.01,
                              "infer_ms": 7.58, "pose_s": 9.38},
               "corri2p": {"size_mb": 141.07, "gflops": 30.84, "gpu_memory_gb": 2.88,
                           "infer_ms": 13.75, "pose_s": 2.97}},
    "table5": {"pc": {"ISS": (0.044, 0.268, 0.076), "Random": (0.199, 0.196, 0.197),
                      "DeepI2P": (0.935, 0.946, 0.938), "CorrI2P": (0.975, 0.911, 0.941)},
               "img": {"SIFT": (0.091, 0.585, 0.156), "Random": (0.329, 0.599, 0.424),
                       "CorrI2P": (0.783, 0.903, 0.838)}},
}

LABEL = {"random": "Random", "score": "Score", "sift": "SIFT", "iss": "ISS"}
# Table II rows (IMG, PC) in the paper's order
SAMPLER_ROWS = (("random", "random"), ("random", "score"), ("score", "random"),
                ("score", "iss"), ("sift", "score"), ("sift", "iss"), ("score", "score"))
# Table V rows given by a Table II method: (IMG, PC) -> (IMG label, PC label)
TABLE5_FROM_SAMPLERS = {("random", "random"): ("Random", "Random"),
                        ("sift", "iss"): ("SIFT", "ISS")}


def _rte_rre(pair: tuple) -> dict:
    return {"rte": pair[0], "rre": pair[1]}


def _table1_paper(name: str) -> dict:
    out = {ds: _rte_rre(PAPER["table1"][ds][name]) for ds in ("kitti", "nuscenes")}
    out["kitti"]["table4"] = PAPER["table4"][name]
    return out


def _table5(img: str | None, pc: str | None) -> tuple[dict, dict]:
    table, paper = {}, {}
    if img:
        table["img"], paper["img"] = img, PAPER["table5"]["img"][img]
    if pc:
        table["pc"], paper["pc"] = pc, PAPER["table5"]["pc"][pc]
    return table, paper


def _specs() -> list[MethodSpec]:
    specs = []
    # --- Table I / IV / V: the paper's compared methods and CorrI2P ---------------------------
    t5, p5 = _table5("CorrI2P", "CorrI2P")
    paper = _table1_paper("corri2p")
    paper["kitti"]["table5"] = p5
    specs.append(MethodSpec(
        "corri2p", "CorrI2P", "corri2p", "correspondence",
        {"img_sampler": "score", "pc_sampler": "score", "solver": "epnp_ransac_paper"},
        ("table1", "table4", "table5", "fig7"), {"table5": t5}, paper))
    specs.append(MethodSpec(
        "grid_cls_epnp", "Grid Cls. + EPnP", "deepi2p", "grid_cls", {},
        ("table1", "table4"), {}, _table1_paper("grid_cls_epnp")))
    paper = _table1_paper("deepi2p_3d")
    specs.append(MethodSpec(
        "deepi2p_3d", "DeepI2P (3D)", "deepi2p", "inverse_projection",
        {"solver": "inverse_projection_3d"}, ("table1", "table4"), {}, paper))
    t5, p5 = _table5(None, "DeepI2P")
    paper = _table1_paper("deepi2p_2d")
    paper["kitti"]["table5"] = p5
    specs.append(MethodSpec(
        "deepi2p_2d", "DeepI2P (2D)", "deepi2p", "inverse_projection",
        {"solver": "inverse_projection_2d"}, ("table1", "table4", "table5"), {"table5": t5},
        paper))
    # --- Table II: samplers, descriptors of the descriptor-loss-only network -----------------
    for img, pc in SAMPLER_ROWS:
        groups: tuple[str, ...] = ("table2", "ablations")
        table: dict = {"table2": {"img": LABEL[img], "pc": LABEL[pc]}}
        paper = {"kitti": {"table2": _rte_rre(PAPER["table2"][(img, pc)])}}
        if (img, pc) in TABLE5_FROM_SAMPLERS:
            t5, p5 = _table5(*TABLE5_FROM_SAMPLERS[(img, pc)])
            groups += ("table5",)
            table["table5"], paper["kitti"]["table5"] = t5, p5
        specs.append(MethodSpec(
            f"sampler_{img}_{pc}", f"IMG {LABEL[img]} / PC {LABEL[pc]}", "corri2p_desc",
            "correspondence", {"img_sampler": img, "pc_sampler": pc,
                               "solver": "epnp_ransac_paper"},
            groups, table, paper, score_network="corri2p" if "score" in (img, pc) else ""))
    # --- Table III: point density --------------------------------------------------------------
    for paper_points, (cpu_points, k) in DENSITY.items():
        key = density_key(paper_points)
        specs.append(MethodSpec(
            key, f"CorrI2P, {paper_points} points", key, "correspondence",
            {"img_sampler": "score", "pc_sampler": "score", "solver": "epnp_ransac_paper"},
            ("table3", "ablations"),
            {"table3": {"paper_points": paper_points, "k": k,
                        "points_by_profile": {"paper": paper_points, "cpu": cpu_points}}},
            {"kitti": {"table3": _rte_rre(PAPER["table3"][paper_points])}}))
    # --- Fig. 7a: attention ablation, compared by feature-matching recall --------------------
    specs.append(MethodSpec(
        "corri2p_gtsel", "CorrI2P (GT overlap)", "corri2p", "correspondence",
        {"img_sampler": "gt", "pc_sampler": "gt", "solver": "epnp_ransac_paper"},
        ("fig7", "ablations")))
    specs.append(MethodSpec(
        "corri2p_noattn", "CorrI2P w/o attention (GT overlap)", "corri2p_noattn",
        "correspondence", {"img_sampler": "gt", "pc_sampler": "gt",
                           "solver": "epnp_ransac_paper"},
        ("fig7", "ablations")))
    # --- extra: CorrI2P with the suite's default (fast) PnP solver -----------------------------
    specs.append(MethodSpec(
        "corri2p_fastpnp", "CorrI2P (pnp_default)", "corri2p", "correspondence",
        {"img_sampler": "score", "pc_sampler": "score", "solver": "pnp_default"}))
    return specs


def register_zoo() -> None:
    for spec in _specs():
        register_method_spec(spec)
