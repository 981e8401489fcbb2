"""Settings of ``doppel-data megadepth`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.colmap.options import ColmapConfig
from doppel_data.config import option


@dataclass(kw_only=True)
class MegaDepthConfig(ColmapConfig):
    """Which MegaDepth pairs to take."""

    root: Path = option(
        help="MegaDepth folder (or any COLMAP model with an images folder).", argument=True
    )
    overlap: tuple[float, float] = option((0.1, 0.7), help="Overlap range of positive pairs.")
    max_pairs: int = option(
        500, min=0, help="Positive pairs per scene at most (each gets a mirror)."
    )
    exclude: list[str] = option([], help="Scenes to leave out (the test landmarks), repeatable.")
    seed: int = option(0, help="Seed of the pair sample and of which side is mirrored.")
