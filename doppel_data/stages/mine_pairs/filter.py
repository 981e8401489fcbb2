"""``doppel-data filter``: the mislabel filter again, alone, on a mined scene."""

from __future__ import annotations

from doppel_data import registry
from doppel_data.errors import UsageError
from doppel_data.scene.folder import Scene
from doppel_data.stages.mine_pairs.config import FilterConfig
from doppel_data.stages.mine_pairs.knn import write_suspicious


def run(config: FilterConfig, scene: Scene) -> registry.Made:
    """Judge every labelled image of a mined scene; returns ``suspicious.parquet``."""
    if not scene.pairs.exists():
        raise UsageError(
            f"{scene.pairs} is missing: run `doppel-data mine-pairs {scene.root}` first"
        )
    pairs = scene.read_pair_graph()  # four columns, as arrow: no 10M Python strings
    judged = write_suspicious(config, scene, pairs)
    return registry.Made(scene.suspicious, judged.summary)
