"""Settings of ``doppel-data megascenes`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass

from doppel_data.bucket.layout import scene_name
from doppel_data.bucket.options import BucketConfig
from doppel_data.config import option
from doppel_data.labels.geo import GeoConfig


@dataclass(kw_only=True)
class MegaScenesConfig(GeoConfig, BucketConfig):
    """Which MegaScenes scene becomes which scene folder. With --lat and --lon, photos whose
    EXIF (as raw_metadata.json records it) gives a position and heading are labelled by
    where the camera stood too (docs/labels.md)."""

    scene_ref: str = option(
        help="Scene id (e.g. 7) or Commons category name (spaces or underscores).",
        argument=True,
    )
    scene: str | None = option(
        None,
        help="Scene folder name (default: a slug of the category; megascenes_<id> for an id).",
    )
    min_inliers: int = option(
        15, min=1, help="A pair is verified with at least this many inliers (as mine-pairs)."
    )
    max_pixels: int = option(60_000_000, min=1, help="Refuse images with more pixels (bomb guard).")

    def scene_name(self) -> str:
        if self.scene:
            return self.scene
        return scene_name(self.scene_ref)
