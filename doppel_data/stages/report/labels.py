"""Where each scene's labels came from: categories, geometry, both, conflicts, decisions, and
for a geo-paired scene its pairs' labels from the cameras' poses."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq

from doppel_data.labels import decisions
from doppel_data.scene.folder import Scene, source_id

SOURCES = ("category", "geometry", "both", "conflict", "review")


def scene_labels(scene: Scene) -> dict[str, Any] | None:
    """Photos by label_source (a conflict a review settled counts as review), the agreement
    of geometry with the categories where both exist (a measured error rate of the category
    labels), why geometry left photos unlabelled, and the pairs the pose rule labelled
    (``pose``: a geo-paired scene's pair labels come from its poses, not its photos' sides);
    None for a scene without geometry."""
    images = scene.label_sources().reset_index()
    images = images[images["status"] == "ok"].drop_duplicates("image_id")
    if images["camera_lat"].isna().all() and images["geo_reason"].isna().all():
        return None  # geometry was off (no landmark position)
    source = images["label_source"].copy()
    settled = images["image_id"].isin(decisions.read(scene).moved) & (source == "conflict")
    source[settled] = "review"
    counts = {k: int((source == k).sum()) for k in SOURCES}
    judged = counts["both"] + counts["conflict"] + counts["review"]
    reasons = Counter(images.loc[images["label_source"].isna(), "geo_reason"].dropna())
    flagged, kept = _votes(scene)
    return {
        **counts,
        "pose": _pose_pairs(scene),
        "images": len(images),
        "agreement": round(counts["both"] / judged, 4) if judged else None,
        "unlabelled": dict(reasons.most_common()),
        "flagged": len(flagged),
        "kept_by_geometry": sorted(kept),
    }


def _pose_pairs(scene: Scene) -> dict[str, int] | None:
    """The pairs geo-pairs labelled by where the cameras stood (``geo_pairs.parquet``), not
    by the photos' sides: their count, positives and negatives; None for a scene it did not
    pair."""
    if not scene.geo_pairs.is_file():
        return None
    label = pq.read_table(scene.geo_pairs, columns=["label"]).column("label").to_pandas()
    return {
        "pairs": int(label.isin([0, 1]).sum()),
        "positives": int((label == 1).sum()),
        "negatives": int((label == 0).sum()),
    }


def _votes(scene: Scene) -> tuple[set[str], set[str]]:
    """The filter's flagged images, and those it out-voted that geometry kept."""
    if not scene.suspicious.is_file():
        return set(), set()
    names = pq.read_schema(scene.suspicious).names
    cols = [c for c in ("image_id", "flagged", "kept_by_geometry") if c in names]
    suspicious = pq.read_table(scene.suspicious, columns=cols).to_pandas()
    kept = (
        suspicious["kept_by_geometry"]
        if "kept_by_geometry" in suspicious
        else suspicious["flagged"] & False
    )
    return set(suspicious.loc[suspicious["flagged"], "image_id"]), set(
        suspicious.loc[kept, "image_id"]
    )


def filtered(
    data_root: Path, scenes: list[str], sets: dict[str, pd.DataFrame], noise: dict[str, Any]
) -> dict[str, dict[str, Any]]:
    """Per scene the mislabel filter judged: images judged, flagged, and by which rule; the
    estimated share of wrong labels in its written pairs (the card's ``label_noise``, over
    every set), and, for a scene that knows its truth (synth's ``true_direction``), the true
    share beside it."""
    out = {}
    for name in scenes:
        scene = Scene(data_root / "scenes" / name)
        verdicts = scene.verdicts()
        if verdicts.judged:
            out[name] = {
                "judged": verdicts.judged,
                "flagged": len(verdicts.flagged),
                "rule": verdicts.rule,
                "estimated_wrong": _estimate(noise, name),
                "true_wrong": _true_wrong(scene, sets),
            }
    return out


def _estimate(noise: dict[str, Any], scene: str) -> float | None:
    found = [s["scenes"][scene] for s in noise.values() if scene in s.get("scenes", {})]
    pairs = sum(f["pairs"] for f in found)
    if not pairs:
        return None
    return sum((f["estimate"] or 0.0) * f["pairs"] for f in found) / pairs


def _true_wrong(scene: Scene, sets: dict[str, pd.DataFrame]) -> float | None:
    """The share of the scene's natural pairs in the sets whose label is not the truth's."""
    images = scene.read_images()
    if "true_direction" not in images:
        return None
    truth = dict(zip(images["image_id"], images["true_direction"], strict=True))
    frames = [df[df["scene"].eq(scene.name) & df["flipped"].isna()] for df in sets.values()]
    pairs = pd.concat(frames) if frames else pd.DataFrame()
    if not len(pairs):
        return None
    same = pairs["image_a"].map(truth) == pairs["image_b"].map(truth)
    return float((same.astype(int) != pairs["label"].astype(int)).mean())


def labels(
    data_root: Path, scenes: list[str], sets: dict[str, pd.DataFrame]
) -> dict[str, dict[str, Any]]:
    """Per scene with geometry: :func:`scene_labels`, and the pairs of the sets that geometry's
    agreement kept (the filter would have left them out)."""
    out = {}
    for name in scenes:
        found = scene_labels(Scene(data_root / "scenes" / name))
        if found is None:
            continue
        kept = set(found.pop("kept_by_geometry"))
        found["kept_by_geometry"] = len(kept)
        found["pairs_kept"] = {
            s: int(
                (
                    df["scene"].eq(name)
                    & (
                        df["image_a"].map(source_id).isin(kept)
                        | df["image_b"].map(source_id).isin(kept)
                    )
                ).sum()
            )
            for s, df in sets.items()
        }
        out[name] = found
    return out
