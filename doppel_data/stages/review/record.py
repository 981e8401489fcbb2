"""Checking a decision against its scene, and writing it (page, undo, CSV import)."""

from __future__ import annotations

import csv
import datetime
from pathlib import Path
from typing import Any

import pandas as pd

from doppel_data.errors import UsageError
from doppel_data.labels import decisions
from doppel_data.labels.directions import LABELS
from doppel_data.stages.review.catalog import SceneData


def problem(data: dict[str, SceneData], row: dict[str, Any], *, undo: bool = False) -> str | None:
    """Why a decision can't be taken (unknown scene, image or pair; a bad decision), or None;
    an undo names only the item."""
    d = data.get(row.get("scene") or "")
    if d is None:
        return f"unknown scene {row.get('scene')!r}"
    kind, decision = row.get("kind"), row.get("decision")
    if kind == "image":
        if row.get("image_id") not in d.images.index:
            return f"scene {d.scene.name} has no image {row.get('image_id')!r}"
        if undo:
            return None
        if decision not in decisions.IMAGE_DECISIONS:
            return f"image decision {decision!r}: use {', '.join(decisions.IMAGE_DECISIONS)}"
        if decision == "move" and row.get("direction") not in LABELS:
            return f"move needs a direction, one of {', '.join(LABELS)}"
        return None
    if kind == "pair":
        a, b = sorted((row.get("image_a") or "", row.get("image_b") or ""))
        if d.inliers(a, b) is None and not _decided(d, a, b):
            return f"scene {d.scene.name} has no verified pair {a!r} {b!r}"
        if undo:
            return None
        if decision not in decisions.PAIR_DECISIONS:
            return f"pair decision {decision!r}: use {', '.join(decisions.PAIR_DECISIONS)}"
        return None
    return f"kind {kind!r}: use image or pair"


def _decided(d: SceneData, a: str, b: str) -> bool:
    frame = decisions.read_frame(d.scene)
    return bool(((frame["image_a"] == a) & (frame["image_b"] == b)).any())


def record(d: SceneData, rows: list[dict[str, Any]]) -> pd.DataFrame:
    """Put the decisions in the scene's file (each replaces the item's earlier one), at once."""
    frame = decisions.read_frame(d.scene)
    now = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    for row in rows:
        entry = _entry(d, row, now)
        frame = pd.concat([_without(frame, entry), pd.DataFrame([entry])], ignore_index=True)
    decisions.write_frame(d.scene, frame)
    return frame


def undo(d: SceneData, row: dict[str, Any]) -> pd.DataFrame:
    frame = _without(decisions.read_frame(d.scene), _entry(d, row, ""))
    decisions.write_frame(d.scene, frame)
    return frame


def _entry(d: SceneData, row: dict[str, Any], when: str) -> dict[str, Any]:
    entry: dict[str, Any] = {f: None for f in decisions.SCHEMA.names}
    entry.update(
        scene=d.scene.name, kind=row["kind"], decision=row.get("decision"), decided_at=when
    )
    if row["kind"] == "image":
        entry["image_id"] = row["image_id"]
        entry["previous"] = d.images.loc[row["image_id"], "direction"]
        entry["direction"] = row.get("direction") if row.get("decision") == "move" else None
    else:
        a, b = sorted((row["image_a"], row["image_b"]))
        entry.update(image_a=a, image_b=b)
        match = d.pairs[(d.pairs["image_a"] == a) & (d.pairs["image_b"] == b)]
        entry["previous"] = str(int(match["label"].iloc[0])) if len(match) else None
    if not isinstance(entry["previous"], str):
        entry["previous"] = None
    return entry


def _without(frame: pd.DataFrame, entry: dict[str, Any]) -> pd.DataFrame:
    if entry["kind"] == "image":
        same = (frame["kind"] == "image") & (frame["image_id"] == entry["image_id"])
    else:
        same = (
            (frame["kind"] == "pair")
            & (frame["image_a"] == entry["image_a"])
            & (frame["image_b"] == entry["image_b"])
        )
    return frame[~same]


def export_csv(data: dict[str, SceneData], out: Path) -> int:
    """Every scene's decisions in the CSV both machines read; returns the number of rows."""
    frames = [decisions.read_frame(d.scene) for d in data.values()]
    frame = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    rows = frame.reindex(columns=decisions.CSV_COLUMNS).astype(object)
    rows = rows.where(rows.notna(), "")
    out.parent.mkdir(parents=True, exist_ok=True)
    rows.to_csv(out, index=False)
    return len(rows)


def import_csv(data: dict[str, SceneData], path: Path) -> int:
    """Take a CSV's decisions; refuse it whole, naming the first bad row, before writing."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames is None or set(decisions.CSV_COLUMNS) - set(reader.fieldnames):
                raise UsageError(f"{path}: the header must be {','.join(decisions.CSV_COLUMNS)}")
            rows = [{k: (v or None) for k, v in r.items()} for r in reader]
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"{path}: can't be read as UTF-8 CSV ({e})") from None
    for line, row in enumerate(rows, start=2):
        why = problem(data, row)
        if why:
            raise UsageError(f"{path} line {line}: {why}; nothing imported")
    by_scene: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        by_scene.setdefault(str(row["scene"]), []).append(row)
    for scene, scene_rows in by_scene.items():
        record(data[scene], scene_rows)
    return len(rows)
