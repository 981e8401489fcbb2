"""Settings of ``doppel-data flip`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass

from doppel_data.colmap.options import ColmapConfig
from doppel_data.config import option


@dataclass(kw_only=True)
class FlipConfig(ColmapConfig):
    """Which positives to mirror; the COLMAP settings must be those the scene was mined with."""

    max_pairs: int = option(1000, min=0, help="Positive pairs mirrored per scene at most.")
    seed: int = option(0, help="Seed of the pair sample and of which side is mirrored.")
