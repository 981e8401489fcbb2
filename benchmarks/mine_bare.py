"""Baseline for mine-pairs: the bare pycolmap calls it makes, once each, on a scene folder.

    python benchmarks/mine_bare.py SCENE_DIR

Extracts every usable image into SCENE_DIR/bare.db and matches all pairs (the same options
as mine-pairs), nothing else. Compare whole-process times with
``doppel-data mine-pairs SCENE_DIR`` on a fresh copy (see docs/benchmarks.md).
"""

from __future__ import annotations

import itertools
import sys
import tempfile
from pathlib import Path

import pyarrow.parquet as pq
import pycolmap

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data.colmap import options as colmap


def main(scene_dir: Path) -> None:
    table = pq.read_table(scene_dir / "images.parquet", columns=["local_path", "status"])
    names = sorted({p for p, s in zip(*table.to_pydict().values(), strict=True) if s == "ok"})
    db = scene_dir / "bare.db"
    db.unlink(missing_ok=True)
    colmap.quiet()
    pycolmap.extract_features(
        db,
        scene_dir,
        image_names=names,
        camera_mode=pycolmap.CameraMode.PER_IMAGE,
        extraction_options=colmap.extraction_options(colmap.ColmapConfig()),
    )
    with tempfile.NamedTemporaryFile("w", suffix=".txt") as f:
        f.write("".join(f"{a} {b}\n" for a, b in itertools.combinations(names, 2)))
        f.flush()
        pairing = pycolmap.ImportedPairingOptions()
        pairing.match_list_path = f.name
        matching = pycolmap.FeatureMatchingOptions()
        matching.max_num_matches = 8192 * 4
        pycolmap.match_image_pairs(
            db,
            matching_options=matching,
            pairing_options=pairing,
            verification_options=colmap.verification_options(),
        )


if __name__ == "__main__":
    main(Path(sys.argv[1]))
