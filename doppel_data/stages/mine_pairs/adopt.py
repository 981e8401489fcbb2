"""``doppel-data adopt SCENE_DIR``: take in pairs matched by another pipeline (hloc, another
matcher) so that ``split`` accepts the scene.

The folder needs ``images.parquet`` and ``pairs.parquet`` (docs/mine.md says how to write them
from hloc). Both are checked against their schemas, every pair's images must be listed and
its label must follow their directions; then the mislabel filter judges the adopted pairs, and
the ``adopt`` marker records the source and the sha256 of both files, so that a later change
to either is caught by ``split`` as it is for a mined scene.
"""

from __future__ import annotations

import logging

import pandas as pd

from doppel_data import registry
from doppel_data.errors import UsageError
from doppel_data.labels.directions import pair_label
from doppel_data.scene.folder import Scene
from doppel_data.stages.mine_pairs.config import AdoptConfig
from doppel_data.stages.mine_pairs.knn import write_suspicious

log = logging.getLogger(__name__)


def _check(scene: Scene, images: pd.DataFrame, pairs: pd.DataFrame) -> None:
    """Every pair names listed, downloaded images, and has the label their directions give."""
    ok = images.loc[images["status"] == "ok"].set_index("image_id")["direction"]
    for side in ("a", "b"):
        unknown = sorted(set(pairs[f"image_{side}"]) - set(ok.index))
        if unknown:
            raise UsageError(
                f"{scene.pairs}: {len(unknown)} images of pairs are not 'ok' rows "
                f"of images.parquet, such as {unknown[0]!r}"
            )
    want = [
        pair_label(ok.get(a), ok.get(b))
        for a, b in zip(pairs["image_a"], pairs["image_b"], strict=True)
    ]
    got = pairs["label"].astype("Int64").tolist()
    wrong = [
        i
        for i, (w, g) in enumerate(zip(want, got, strict=True))
        if (w is None) != pd.isna(g) or (w is not None and w != g)
    ]
    if wrong:
        r = pairs.iloc[wrong[0]]
        raise UsageError(
            f"{scene.pairs}: {len(wrong)} pairs have a label their directions do "
            f"not give, such as {r['image_a']} / {r['image_b']} (label "
            f"{r['label']}); label 1: same side, 0: opposite sides"
        )


def run(config: AdoptConfig, scene: Scene) -> registry.Made:
    """Check, filter and mark the scene; returns ``suspicious.parquet``."""
    scene = Scene.of(scene)
    hloc = config.from_hloc is not None  # its pairs.parquet is written here, from hloc's files
    for path, what in ((scene.images, "images.parquet"), (scene.pairs, "pairs.parquet")):
        if not path.is_file() and not (hloc and path == scene.pairs):
            raise UsageError(
                f"{scene.root}: no {what} to adopt (docs/mine.md: pairs from another pipeline)"
            )
    if config.from_hloc is not None:
        from doppel_data.stages.mine_pairs.from_hloc import write_pairs

        write_pairs(scene, config.from_hloc, config.min_inliers)
    images = scene.read_images()
    pairs = scene.read_pairs().drop(columns="suspicious")  # checked against its schema
    _check(scene, images, pairs)
    judged = write_suspicious(config, scene, pairs)
    summary = {
        "source": config.source,
        "pairs": len(pairs),
        "verified": int(pairs["verified"].sum()),
        **judged.summary,
    }
    log.info("%s: adopted %s pairs from %s", scene.name, f"{len(pairs):,}", config.source)
    return registry.Made(scene.suspicious, summary)
