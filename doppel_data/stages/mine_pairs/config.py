"""Settings of ``mine-pairs`` and ``filter`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.cluster_options import ClusterOptions
from doppel_data.colmap.options import ColmapConfig
from doppel_data.config import option, option_like


@dataclass(kw_only=True)
class FilterConfig:
    """How the mislabel filter decides that an image is filed under the wrong direction."""

    rule: str = option(
        "evidence",
        choices=("evidence", "margin", "paper"),
        help="evidence: flag a photo whose pairs, weighed by how many inliers they have and "
        "where those fall, say it more likely shows another side (--max-doubt; pairs "
        "without that evidence fall back to margin); margin: flag a photo that matches "
        "another side more than its own, by more than its side's photos do; paper: the "
        "supplement's KNN vote (--knn-k, --min-agreement). docs/mine.md has all three "
        "measured.",
    )
    max_doubt: float = option(
        0.5,
        min=0,
        max=1,
        help="evidence rule: flag a photo whose probability of being misfiled is above this.",
    )
    margin_z: float = option(
        2.5,
        min=0,
        help="margin rule: flag a photo whose margin is this many robust deviations above "
        "its side's median.",
    )
    knn_k: int = option(
        5, min=1, help="Neighbours that vote on each image's label (paper rule; review page)."
    )
    min_agreement: float = option(
        0.5,
        min=0,
        max=1,
        help="paper rule: flag an image when fewer than this share of its neighbours agree.",
    )
    min_neighbours: int = option(
        2, min=1, help="Images with fewer verified partners are not judged."
    )


@dataclass(kw_only=True)
class MineConfig(ColmapConfig, FilterConfig, ClusterOptions):
    """Pair selection, on top of the COLMAP and filter settings."""

    exhaustive_max: int = option(
        300, min=0, help="Match all pairs up to this many images; retrieval above."
    )
    k: int = option(50, min=1, help="Retrieval: candidate partners per image.")
    executor: str = option_like(
        ClusterOptions,
        "executor",
        help="local (this machine) or ray: the scene's extraction and matching in shards "
        "on a Ray cluster (the scene folder on storage every node sees; docs/scale.md).",
    )


@dataclass(kw_only=True)
class AdoptConfig(FilterConfig):
    """Pairs matched elsewhere, taken in as if mined here."""

    source: str = option(
        "external",
        help="Where the pairs came from (say 'hloc superpoint+lightglue'), kept in the marker.",
    )
    from_hloc: Path | None = option(
        None,
        help="A folder of hloc's files for this scene (a pairs .txt, features and matches "
        ".h5): each pair is verified here with pycolmap, as mine-pairs verifies, into "
        "pairs.parquet (docs/matches.md).",
    )
    min_inliers: int = option(
        15, min=1, help="--from-hloc: a pair is verified with at least this many inliers."
    )
