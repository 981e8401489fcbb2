"""The landmark list: ``scene, category, split``, read once here.

The list the package ships (``manifests/landmarks.csv`` at the top of the project, carried
in the wheel as ``doppel_data/manifests/``) is the default wherever the tool runs from.
"""

from __future__ import annotations

import csv
from importlib import resources
from pathlib import Path

from doppel_data.errors import UsageError

PACKAGED = "landmarks.csv"


def landmarks_path(path: Path | None) -> Path:
    """``path``, or the packaged list when it is None."""
    if path is not None:
        return path
    return Path(str(resources.files("doppel_data") / "manifests" / PACKAGED))


def read_landmarks(path: Path | None) -> list[dict[str, str]]:
    """Rows with ``scene``, ``category`` and ``split`` (train or test), stripped."""
    path = landmarks_path(path)
    if not path.is_file():
        raise UsageError(f"{path}: no such landmark list")
    with open(path, newline="", encoding="utf-8") as f:
        rows = [{k: (v or "").strip() for k, v in r.items()} for r in csv.DictReader(f)]
    for n, row in enumerate(rows, 2):
        if (
            not row.get("scene")
            or not row.get("category")
            or row.get("split") not in ("train", "test")
        ):
            raise UsageError(f"{path}:{n}: need scene, category and split (train or test)")
    return rows
