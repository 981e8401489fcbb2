"""The landmark list (``manifests/landmarks.csv``): ``scene, category, split``, read once here."""

from __future__ import annotations

import csv
from pathlib import Path

from doppel_data.errors import UsageError


def read_landmarks(path: Path) -> list[dict[str, str]]:
    """Rows with ``scene``, ``category`` and ``split`` (train or test), stripped."""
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
