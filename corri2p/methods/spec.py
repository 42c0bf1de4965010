"""What a registered method is: a trained network (by key) plus an inference pipeline with its
options, the leaderboard groups it belongs to and what the paper reports for it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["MethodSpec", "GROUPS"]

GROUPS = ("table1", "table2", "table3", "table4", "table5", "fig7", "ablations", "all")


@dataclass(frozen=True)
class MethodSpec:
    """A method of the zoo.

    Attributes:
        name: registry name (``corri2p``, ``grid_cls_epnp``, ``deepi2p_2d``, ...).
        label: how tables print it (``CorrI2P``, ``Grid Cls. + EPnP``).
        network: key of the trained network it uses; methods sharing a key share one training
            run (DeepI2P's classifier serves Grid Cls., DeepI2P 2D and 3D).
        pipeline: inference pipeline (``correspondence``, ``grid_cls``, ``inverse_projection``).
        options: pipeline options (samplers, thresholds, solver name and settings).
        groups: leaderboard groups (``table1`` ... ``fig7``, ``ablations``).
        table: per-table row keys, e.g. ``{"table2": {"img": "Random", "pc": "Score"}}``.
        paper: the paper's numbers for it, per dataset, e.g.
            ``{"kitti": {"rte": (0.74, 0.65), "rre": (2.07, 1.64)}}``.
        score_network: key of a second trained network whose overlap scores replace those of
            ``network`` (the Score samplers of Table II, whose descriptors come from the
            network trained with the descriptor loss only); "" when none.
    """

    name: str
    label: str
    network: str
    pipeline: str
    options: dict[str, Any] = field(default_factory=dict)
    groups: tuple[str, ...] = ()
    table: dict[str, dict[str, Any]] = field(default_factory=dict)
    paper: dict[str, dict[str, Any]] = field(default_factory=dict)
    score_network: str = ""

    @property
    def networks(self) -> tuple[str, ...]:
        """Every network key this method needs trained (``network`` first)."""
        return (self.network, self.score_network) if self.score_network else (self.network,)
