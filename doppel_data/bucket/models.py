"""A scene's published COLMAP models: found in the bucket and fetched, nothing else.

MegaScenes publishes each reconstruction at ``reconstruct/AAA/BBB/colmap/<N>/`` with
``cameras.bin``, ``images.bin`` and ``points3D.bin`` (N = 0, 1, ...), by the account of a
project that read the real bucket (varunm18/diffusion-time-machine, ``megascenes/s3.py``);
the dataset's README says ``sparses/<N>/``. Both are accepted. Models are found by probing N
until one is missing, which works on every root (HTTPS has no listing here), and stop at the
first gap, as the numbering has none.
"""

from __future__ import annotations

from pathlib import Path

from doppel_data.bucket.layout import scene_folder
from doppel_data.bucket.roots import Missing, Root

MODEL_FILES = ("cameras.bin", "images.bin", "points3D.bin")
LAYOUTS = ("colmap", "sparses")  # as published; as the README says
MAX_MODELS = 1000  # a bound on the probing, far above any scene's count


def model_key(scene_id: int, layout: str, n: int, file: str) -> str:
    return f"reconstruct/{scene_folder(scene_id)}/{layout}/{n}/{file}"


def fetch_models(root: Root, scene_id: int, dest: Path) -> list[Path]:
    """Every model of the scene fetched into ``dest/<N>/`` (the three files each), in order;
    none when the scene has no reconstruction. A model whose ``images.bin`` is there but
    another file is not is an error of the bucket (:class:`Missing`)."""
    for layout in LAYOUTS:
        found = []
        for n in range(MAX_MODELS):
            folder = dest / str(n)
            try:
                root.fetch(model_key(scene_id, layout, n, "images.bin"), folder / "images.bin")
            except Missing:
                break
            for file in MODEL_FILES:
                root.fetch(model_key(scene_id, layout, n, file), folder / file)
            found.append(folder)
        if found:
            return found
    return []
