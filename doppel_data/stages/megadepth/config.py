"""Settings of ``doppel-data megadepth`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.bucket.layout import scene_name
from doppel_data.bucket.options import BucketConfig
from doppel_data.colmap.options import ColmapConfig
from doppel_data.config import option
from doppel_data.errors import UsageError
from doppel_data.scene import paths


@dataclass(kw_only=True)
class MegaDepthConfig(ColmapConfig, BucketConfig):
    """Which MegaDepth pairs to take: from a MegaDepth folder, or from a MegaScenes scene's
    published reconstructions (--megascenes, read from --root as the megascenes import
    reads the bucket)."""

    folder: Path | None = option(
        None,
        help="MegaDepth folder (or any COLMAP model with an images folder); none with "
        "--megascenes.",
        argument=True,
    )
    megascenes: str | None = option(
        None,
        help="A MegaScenes scene (id or category name, as megascenes takes it): its published "
        "models give the pairs, into OUT/<scene>.",
    )
    scene: str | None = option(
        None, help="With --megascenes: the scene folder's name (default: as megascenes names it)."
    )
    overlap: tuple[float, float] = option((0.1, 0.7), help="Overlap range of positive pairs.")
    max_pairs: int = option(
        500, min=0, help="Positive pairs per scene at most (each gets a mirror)."
    )
    exclude: list[str] = option([], help="Scenes to leave out (the test landmarks), repeatable.")
    seed: int = option(0, help="Seed of the pair sample and of which side is mirrored.")
    collapsed_share: float = option(
        0.1,
        min=0.0,
        max=1.0,
        help="With --megascenes: a model is named collapsed (two sides registered as one "
        "surface) when at least this share of its candidate pairs of labelled photos join "
        "opposite sides.",
    )
    max_pixels: int = option(60_000_000, min=1, help="Refuse images with more pixels (bomb guard).")

    def check(self) -> None:
        lo, hi = self.overlap
        if not 0 <= lo < hi <= 1:
            raise UsageError(f"--overlap {lo} {hi}: need 0 <= low < high <= 1")
        if (self.folder is None) == (self.megascenes is None):
            raise UsageError("give a MegaDepth FOLDER or --megascenes SCENE (one of them)")
        if self.scene is not None and self.megascenes is None:
            raise UsageError("--scene names a --megascenes scene's folder; give --megascenes")

    def hosts(self) -> tuple[str, ...]:
        """The bucket with --megascenes; a MegaDepth folder asks nothing."""
        return (self.root,) if self.megascenes is not None else ()

    def scene_name(self) -> str:
        """The folder of the --megascenes scene under OUT."""
        if self.megascenes is None:
            raise UsageError("no --megascenes scene")
        name = self.scene or scene_name(self.megascenes)
        return paths.scene_name(name, where="--scene")

    def written_folder(self, target: Path) -> Path:
        """A --megascenes run writes (and locks, and marks) its scene's folder alone, so
        several scenes run into one OUT, at once; a MegaDepth folder writes OUT."""
        return target if self.megascenes is None else target / self.scene_name()
