"""COLMAP settings: one dataclass for every stage that fills a database, and its fingerprint.

Seen on pycolmap 4.2.1: ``min_num_inliers`` also drops the raw matches of pairs below it, so
COLMAP's own threshold is 0 and ``--min-inliers`` decides ``verified`` afterwards; RANSAC is
seeded. pycolmap is imported inside the functions: the CLI's help must not pay for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from doppel_data.config import digest, option
from doppel_data.errors import UsageError

RANSAC_SEED = 0
FEATURE = "sift"
MATCHER = "sift-nearest-neighbour"


@dataclass(kw_only=True)
class ColmapConfig:
    """Feature extraction and verification: mine-pairs, flip and megadepth share them."""

    device: str = option(
        "auto",
        choices=("auto", "cpu", "cuda"),
        help="auto, cpu or cuda (needs a CUDA build of pycolmap).",
        key=False,
    )
    max_image_size: int = option(
        1024, min=16, help="Images are resized to this longest side for SIFT."
    )
    max_num_features: int = option(8192, min=1, help="SIFT features per image at most.")
    min_inliers: int = option(
        15, min=1, help="Verified when a pair has at least this many inliers."
    )


# fields of ColmapConfig that change what the database holds (min_inliers and device do not)
DATABASE_FIELDS = ("max_image_size", "max_num_features")


def max_num_matches(config: ColmapConfig) -> int:
    return max(config.max_num_features, 1024) * 4


def database_settings(config: ColmapConfig) -> dict[str, Any]:
    """Everything that decides a database's features and matches, named."""
    import pycolmap

    return {
        "feature": FEATURE,
        "max_image_size": config.max_image_size,
        "max_num_features": config.max_num_features,
        "matcher": MATCHER,
        "max_num_matches": max_num_matches(config),
        "colmap_min_num_inliers": 0,
        "ransac_seed": RANSAC_SEED,
        "pycolmap": ".".join(pycolmap.__version__.split(".")[:2]),
    }


def settings_fingerprint(settings: dict[str, Any]) -> str:
    return digest(settings)


def device(name: str) -> Any:
    """``--device``: auto uses CUDA when this pycolmap build has it."""
    import pycolmap

    devices = {
        "auto": pycolmap.Device.auto,
        "cpu": pycolmap.Device.cpu,
        "cuda": pycolmap.Device.cuda,
    }
    if name not in devices:
        raise UsageError(f"--device {name}: use auto, cpu or cuda")
    if name == "cuda" and not pycolmap.has_cuda:
        raise UsageError(
            "--device cuda: this pycolmap build has no CUDA; use auto or cpu, or install the "
            "CUDA build as docs/scale.md says (pip install 'doppel-data[cuda]', then "
            "pip install --force-reinstall --no-deps pycolmap-cuda12)"
        )
    return devices[name]


def quiet() -> None:
    """COLMAP logs every image at INFO; keep its warnings and errors."""
    import pycolmap

    pycolmap.logging.minloglevel = 1


def extraction_options(config: ColmapConfig) -> Any:
    import pycolmap

    opts = pycolmap.FeatureExtractionOptions()
    opts.max_image_size = config.max_image_size
    opts.sift.max_num_features = config.max_num_features
    return opts


def matching_options(config: ColmapConfig) -> Any:
    import pycolmap

    opts = pycolmap.FeatureMatchingOptions()
    opts.max_num_matches = max_num_matches(config)
    return opts


def verification_options() -> Any:
    import pycolmap

    opts = pycolmap.TwoViewGeometryOptions()
    opts.min_num_inliers = 0  # keep the raw matches of every pair; our threshold applies later
    opts.ransac.random_seed = RANSAC_SEED
    return opts
