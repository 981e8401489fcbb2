"""Settings of ``doppel-data flip`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass

from doppel_data.colmap.options import ColmapConfig
from doppel_data.config import option

STAMPED = "default: the setting the scene's database was filled with (mine-pairs stamps it)"


@dataclass(kw_only=True)
class FlipConfig(ColmapConfig):
    """Which positives to mirror; the COLMAP settings are those the scene was mined with."""

    # unset: the database's own; a value that differs from it is refused, naming the flag
    max_image_size: int | None = option(  # type: ignore[assignment]
        None, min=16, help=f"Images are resized to this longest side for SIFT ({STAMPED})."
    )
    max_num_features: int | None = option(  # type: ignore[assignment]
        None, min=1, help=f"SIFT features per image at most ({STAMPED})."
    )
    min_inliers: int | None = option(  # type: ignore[assignment]
        None, min=1, help=f"Verified when a pair has at least this many inliers ({STAMPED})."
    )
    max_pairs: int = option(1000, min=0, help="Positive pairs mirrored per scene at most.")
    seed: int = option(0, help="Seed of the pair sample and of which side is mirrored.")
