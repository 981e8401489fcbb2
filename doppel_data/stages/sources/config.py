"""Settings of ``import-folder`` and ``synth`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option
from doppel_data.labels.geo import GeoConfig


@dataclass(kw_only=True)
class ImportConfig(GeoConfig):
    """Which folder tree becomes which scene."""

    root: Path = option(
        help="Folder with one subfolder per direction; with --lat and --lon, photos whose EXIF "
        "says where they were taken may lie anywhere in it.",
        argument=True,
    )
    scene: str = option(help="Scene folder name.")
    max_mb: int = option(200, min=1, help="Refuse files larger than this many megabytes.")
    license: str = option(
        "own photo",
        help="The photos' license as credits and split's --licenses read it "
        "(e.g. 'CC BY-SA 4.0'; the default, 'own photo', is allowed by split).",
    )
    author: str | None = option(None, help="The photographer, written into the credits.")
    poses: str | None = option(
        None,
        help="Where the cameras stood (for geo-pairs): 'exif' (each photo's GPS and "
        "GPSImgDirection), a CSV (file,lat,lon,heading[,fov,altitude,captured_at,sequence]) "
        "or a JSON list of Mapillary API v4 image records; ROOT may then be a flat folder. A "
        "file's pose wins over EXIF (docs/geo-pairs.md).",
    )
    fov: float = option(
        60.0,
        min=1.0,
        max=360.0,
        help="Horizontal field of view (degrees) of a photo whose pose file and EXIF say none.",
    )

    def scene_name(self) -> str:
        return self.scene


@dataclass(kw_only=True)
class SynthConfig(GeoConfig):
    """The synthetic scene to render."""

    scene: str = option(
        "synth",
        help="Scene folder name. With --lat and --lon, every render carries EXIF GPS "
        "and heading of a camera placed on its true side.",
    )
    seed: int = option(0, help="Random seed: the same seed gives the same files.")
    views: int = option(6, min=1, max=100, help="Photos per facade.")
    mislabel: int = option(0, min=0, help="Images filed under the opposite direction.")
    difficulty: float = option(
        0.87,
        min=0,
        max=1,
        help="How alike the two facades are and how little two photos overlap. The default "
        "puts the #matches baseline's test AP near the paper's (about 86 against its 83.4; "
        "benchmarks/synth_difficulty.py); 0: easy negatives.",
    )
    width: int = option(640, min=64, max=4096, help="Photo width in pixels (height is 3/4 of it).")
    buildings: int = option(
        1,
        min=1,
        max=20,
        help="Unrelated buildings in the scene (sparse overlap, as in a large Commons scene).",
    )
    layout: str = option(
        "apart",
        choices=("apart", "street"),
        help="With --lat and --lon, where the cameras stand: 'apart', 40-200 m out on each "
        "facade's side of the building; 'street', in a 30 m stretch of street between the two "
        "look-alike facades, which face each other across it (docs/geo-pairs.md).",
    )

    def scene_name(self) -> str:
        return self.scene
