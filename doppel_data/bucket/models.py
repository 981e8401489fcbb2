"""A scene's published COLMAP models: found in the bucket and fetched, nothing else.

MegaScenes publishes each reconstruction at ``reconstruct/AAA/BBB/colmap/<N>/`` with
``cameras.bin``, ``images.bin`` and ``points3D.bin`` (N = 0, 1, ...), by the account of a
project that read the real bucket (varunm18/diffusion-time-machine, ``megascenes/s3.py``);
the dataset's README says ``sparses/<N>/``. Both are accepted. The models are the numbered
folders the root lists: a mirror folder, ``s3://``, and over HTTPS S3's anonymous
ListObjectsV2 (``?list-type=2``, page after page), so a gap in the numbering keeps the later
models. Where an HTTPS server refuses to list (403), they are found by probing N until one is
missing. What was found is kept beside the models (``models.json``), so a rerun asks the
bucket nothing.
"""

from __future__ import annotations

import json
from pathlib import Path

from doppel_data.bucket.layout import scene_folder
from doppel_data.bucket.roots import Missing, Root
from doppel_data.colmap.models import MODEL_FILES
from doppel_data.scene.files import write_bytes_atomic

LAYOUTS = ("colmap", "sparses")  # as published; as the README says
MAX_MODELS = 1000  # a bound on the probing, far above any scene's count
FOUND = "models.json"


def model_key(scene_id: int, layout: str, n: int, file: str) -> str:
    return f"reconstruct/{scene_folder(scene_id)}/{layout}/{n}/{file}"


def fetch_models(root: Root, scene_id: int, dest: Path) -> list[Path]:
    """Every model of the scene fetched into ``dest/<N>/`` (the three files each), in order;
    none when the scene has no reconstruction. A model whose ``images.bin`` is there but
    another file is not is an error of the bucket (:class:`Missing`)."""
    found = dest / FOUND
    if found.is_file():
        known = json.loads(found.read_text())
        layout, numbers = known["layout"], known["models"]
    else:
        layout, numbers = _find(root, scene_id, dest)
    folders = []
    for n in numbers:
        for file in MODEL_FILES:
            root.fetch(model_key(scene_id, layout, n, file), dest / str(n) / file)
        folders.append(dest / str(n))
    if not found.is_file():
        write_bytes_atomic(found, json.dumps({"layout": layout, "models": numbers}).encode())
    return folders


def _find(root: Root, scene_id: int, dest: Path) -> tuple[str, list[int]]:
    """The layout and numbers of the scene's models: listed, else probed."""
    for layout in LAYOUTS:
        listed = root.folders(f"reconstruct/{scene_folder(scene_id)}/{layout}")
        if listed is not None:
            numbers = sorted(int(n) for n in listed if n.isdigit())
        else:
            numbers = []
            for n in range(MAX_MODELS):
                try:  # kept: the probe is the model's first file
                    root.fetch(
                        model_key(scene_id, layout, n, "images.bin"), dest / str(n) / "images.bin"
                    )
                except Missing:
                    break
                numbers.append(n)
        if numbers:
            return layout, numbers
    return LAYOUTS[0], []
