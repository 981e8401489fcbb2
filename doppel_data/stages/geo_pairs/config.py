"""Settings of ``doppel-data geo-pairs`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from doppel_data.colmap.options import ColmapConfig
from doppel_data.config import option
from doppel_data.errors import UsageError


@dataclass(kw_only=True)
class GeoPairsConfig(ColmapConfig):
    """Which pairs the cameras' poses make candidates (docs/geo-pairs.md), matched with COLMAP
    under the project's verification settings."""

    max_distance: float = option(
        30.0, min=0.0, help="A positive's cameras stand at most this many metres apart."
    )
    max_turn: float = option(
        45.0, min=0.0, max=180.0, help="A positive's headings differ by at most this (degrees)."
    )
    min_overlap: float = option(
        0.3,
        min=0.0,
        max=1.0,
        help="A positive's view cones share at least this share of the smaller cone's area.",
    )
    depth: float = option(
        60.0, min=1.0, help="How far a view cone reaches on the ground plane (metres)."
    )
    near: float = option(
        30.0, min=0.0, help="A negative's cameras stand at most this many metres apart."
    )
    opposite: float = option(
        160.0,
        min=0.0,
        max=180.0,
        help="A negative's headings differ by at least this (degrees): back to back, or facing "
        "each other across a street.",
    )
    min_gap: float = option(
        2.0,
        min=0.0,
        help="Frames of one sequence less than this many seconds apart are never a pair "
        "(near-duplicates).",
    )
    dry_run: bool = option(
        False, help="Find and count the candidates; match and write nothing.", key=False
    )

    def check(self) -> None:
        if not self.max_turn < self.opposite:
            raise UsageError(
                f"--max-turn {self.max_turn} must be below --opposite {self.opposite}: a pair "
                "would be a positive and a negative at once"
            )

    def rule(self) -> Any:
        """The rule these options make (:class:`doppel_data.labels.poses.PoseRule`)."""
        from doppel_data.labels.poses import PoseRule

        return PoseRule(
            max_distance=self.max_distance,
            max_turn=self.max_turn,
            min_overlap=self.min_overlap,
            depth=self.depth,
            near=self.near,
            opposite=self.opposite,
        )
