"""The landmark list: ``scene, category, split``, read once here.

The list the package ships (``manifests/landmarks.csv`` at the top of the project, carried
in the wheel as ``doppel_data/manifests/``) is the default wherever the tool runs from.
"""

from __future__ import annotations

import csv
from importlib import resources
from pathlib import Path

from doppel_data.errors import UsageError
from doppel_data.paths import scene_name

PACKAGED = "landmarks.csv"
SPLITS = ("train", "test")


def landmarks_path(path: Path | None) -> Path:
    """``path``, or the packaged list when it is None."""
    if path is not None:
        return path
    return Path(str(resources.files("doppel_data") / "manifests" / PACKAGED))


def read_landmarks(path: Path | None) -> list[dict[str, str]]:
    """Rows with ``scene``, ``category`` and ``split`` (train or test), stripped; each scene
    once, its name a folder name (:func:`doppel_data.paths.scene_name`)."""
    path = landmarks_path(path)
    if not path.is_file():
        raise UsageError(f"{path}: no such landmark list")
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            rows = [(reader.line_num, r) for r in reader]
    except UnicodeDecodeError as e:
        raise UsageError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start})") from None
    except csv.Error as e:
        raise UsageError(f"{path}: not a CSV file ({e})") from None
    out, seen = [], {}
    for line, raw in rows:
        if None in raw:
            raise UsageError(f"{path}:{line}: more fields than the header names")
        row = {k: (v or "").strip() for k, v in raw.items()}
        if not row.get("scene") or not row.get("category") or row.get("split") not in SPLITS:
            raise UsageError(f"{path}:{line}: need scene, category and split (train or test)")
        scene_name(row["scene"], where=f"{path}:{line}: scene")
        if row["scene"] in seen:
            raise UsageError(f"{path}:{line}: scene {row['scene']} is listed twice (also on "
                             f"line {seen[row['scene']]}); one row per scene")  # fmt: skip
        seen[row["scene"]] = line
        out.append(row)
    return out
