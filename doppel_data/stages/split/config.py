"""Settings of ``doppel-data split`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option
from doppel_data.publish.licenses import DEFAULT_LICENSES, FAMILIES, allowed_families


@dataclass(kw_only=True)
class SplitConfig:
    """Caps, seed and leakage thresholds; defaults follow the paper."""

    scenes: Path = option(help="Folder of scene folders (crawl, import-folder or synth output).")
    landmarks: Path | None = option(
        None, help="CSV of scene,category,split (default: the list the package ships)."
    )
    megadepth: Path | None = option(None, help="Folder of MegaDepth scene folders (megadepth).")
    skip_unfinished: bool = option(
        False,
        help="Leave out scenes whose mining or flip did not finish (default: refuse them).",
    )
    max_pairs: int = option(
        3000, min=0, help="Pairs per training scene at most (train and train_flip)."
    )
    max_test_pairs: int | None = option(
        None, min=0, help="Pairs per test scene at most (balanced)."
    )
    test_pairs: int | None = option(
        4660,
        min=0,
        help="Test pairs in all at most (the paper's 4,660), taken evenly from each test "
        "scene's balanced pairs; none: no total cap.",
    )
    max_megadepth_pairs: int = option(3000, min=0, help="Pairs per MegaDepth scene at most.")
    licenses: str = option(
        DEFAULT_LICENSES,
        help="License families allowed in the sets, comma-separated (of: "
        + ", ".join(FAMILIES)
        + "). An image with no or another license leaves every set, and "
        "so does one with no author unless public domain or CC0 (docs/publish.md).",
    )
    name: str | None = option(
        None,
        help="The dataset's name in its Croissant and Hugging Face cards (default: the "
        "manifest folder's name).",
    )
    creator: str = option(
        "", help="Who made the dataset, comma-separated names, for the cards (docs/publish.md)."
    )
    seed: int = option(0, help="Seed of every sample.")
    include_suspicious: bool = option(False, help="Keep pairs touching KNN-flagged images.")
    include_unverified: bool = option(False, help="Keep pairs below --min-inliers of mining.")
    phash_threshold: int = option(
        6,
        min=0,
        max=64,
        help="Images whose 64-bit dHash differ in at most this many bits are the same photo.",
    )
    hash_cache: Path | None = option(
        None,
        help="Where photos' dHashes are kept by content between splits "
        "(default: $XDG_CACHE_HOME/doppel-data, else ~/.cache/doppel-data).",
        key=False,
    )

    def check(self) -> None:
        allowed_families(self.licenses)
