"""The landmark list: ``scene, category, split``, read once here.

Optional columns: ``lat`` and ``lon`` (the landmark's position), ``source`` (``commons``, the
default, or ``megascenes``) and ``megascenes_id`` (the scene id; without it ``category`` names
the MegaScenes scene). A ``megascenes`` row whose split is ``megadepth`` gives MegaDepth-style
training pairs from the scene's published reconstructions (``megadepth --megascenes``). A
``folder:PATH`` row with a ``poses`` column (a pose file, or ``exif``) is imported with those
poses and paired by them (``geo-pairs``) instead of ``mine-pairs``.

The list the package ships (``landmarks/landmarks.csv`` at the top of the project, carried
in the wheel as ``doppel_data/labels/lists/``) is the default wherever the tool runs from.
"""

from __future__ import annotations

import csv
import io
from importlib import resources
from pathlib import Path
from typing import Any

from doppel_data.errors import UsageError
from doppel_data.scene.files import write_bytes_atomic
from doppel_data.scene.paths import scene_name

PACKAGED = "landmarks.csv"
PACKAGED_FLIP = "landmarks_flip.csv"  # training scenes beyond the paper's named ones
SPLITS = ("train", "test", "megadepth")  # megadepth: a MegaScenes scene's models, for training
SOURCES = ("commons", "megascenes")


def landmarks_path(path: Path | None, packaged: str = PACKAGED) -> Path:
    """``path``, or the packaged list when it is None."""
    if path is not None:
        return path
    return Path(str(resources.files("doppel_data.labels") / "lists" / packaged))


def read_lists(
    main: Path | None, flip: Path | None, *, packaged_flip: bool
) -> list[dict[str, Any]]:
    """The rows of a build: the main list, then the flip-only list (``flip``, or the packaged
    one with ``packaged_flip``), whose rows must all be training scenes; each scene once."""
    rows = [{**r, "list": str(landmarks_path(main))} for r in read_landmarks(main)]
    if flip is None and not packaged_flip:
        return rows
    flip_path = landmarks_path(flip, PACKAGED_FLIP)
    first = {r["scene"]: r["list"] for r in rows}
    for row in read_landmarks(flip_path):
        if row["split"] != "train":
            raise UsageError(
                f"{flip_path}: scene {row['scene']} is {row['split']}; the "
                "flip-only list holds training scenes only"
            )
        if row["scene"] in first:
            raise UsageError(
                f"{flip_path}: scene {row['scene']} is also in {first[row['scene']]}"
                "; one row per scene"
            )
        rows.append({**row, "list": str(flip_path)})
    return rows


def write_landmarks(rows: list[dict[str, Any]], path: Path) -> Path:
    """One CSV of several lists (the build's ``OUT/landmarks.csv``, which split reads)."""
    columns = ["scene", "category", "split"]
    columns += sorted({k for r in rows for k in r} - set(columns))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", restval="")
    writer.writeheader()
    writer.writerows(rows)
    write_bytes_atomic(path, buf.getvalue().encode())
    return path


def read_landmarks(path: Path | None) -> list[dict[str, str]]:
    """Rows with ``scene``, ``category`` and ``split`` (train or test), stripped; each scene
    once, its name a folder name (:func:`doppel_data.scene.paths.scene_name`)."""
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
    out: list[dict[str, Any]] = []
    seen: dict[str, int] = {}
    for line, raw in rows:
        if None in raw:
            raise UsageError(f"{path}:{line}: more fields than the header names")
        row = {k: (v or "").strip() for k, v in raw.items()}
        if not row.get("scene") or not row.get("category") or row.get("split") not in SPLITS:
            raise UsageError(
                f"{path}:{line}: need scene, category and split (train, test or megadepth)"
            )
        scene_name(row["scene"], where=f"{path}:{line}: scene")
        if row["scene"] in seen:
            raise UsageError(
                f"{path}:{line}: scene {row['scene']} is listed twice (also on "
                f"line {seen[row['scene']]}); one row per scene"
            )
        seen[row["scene"]] = line
        _check_position(row, f"{path}:{line}")
        _check_source(row, f"{path}:{line}")
        out.append(row)
    return out


def _check_position(row: dict[str, str], where: str) -> None:
    """The optional ``lat`` and ``lon`` columns: both or neither, in range."""
    lat, lon = row.get("lat", ""), row.get("lon", "")
    if not lat and not lon:
        return
    try:
        ok = -90 <= float(lat) <= 90 and -180 <= float(lon) <= 180
    except ValueError:
        ok = False
    if not ok:
        raise UsageError(
            f"{where}: lat {lat!r}, lon {lon!r}: give both, in degrees "
            "(-90..90, -180..180), or neither"
        )


def _check_source(row: dict[str, str], where: str) -> None:
    source = row.get("source", "")
    if source and source not in SOURCES:
        raise UsageError(f"{where}: source {source!r}: use {' or '.join(SOURCES)}")
    sid = row.get("megascenes_id", "")
    if sid and not sid.isdigit():
        raise UsageError(f"{where}: megascenes_id {sid!r}: a MegaScenes scene id is a number")
    if sid and source != "megascenes":
        raise UsageError(f"{where}: megascenes_id {sid} needs source megascenes")
    if row.get("poses") and not row["category"].startswith("folder:"):
        raise UsageError(
            f"{where}: poses {row['poses']!r} go with a category folder:PATH (import-folder "
            "--poses)"
        )
    if row["split"] == "megadepth" and source != "megascenes":
        raise UsageError(
            f"{where}: split megadepth takes a MegaScenes scene's reconstructions: "
            "needs source megascenes"
        )


def position(row: dict[str, str]) -> dict[str, float]:
    """``{"lat": ..., "lon": ...}`` of a landmark row with a position, else ``{}``."""
    if row.get("lat") and row.get("lon"):
        return {"lat": float(row["lat"]), "lon": float(row["lon"])}
    return {}
