"""What there is to review: each mined scene's flagged images and doubtful pairs."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from doppel_data.errors import UsageError
from doppel_data.labels import decisions
from doppel_data.labels.directions import LABELS
from doppel_data.scene.files import read_checked
from doppel_data.scene.folder import Scene
from doppel_data.scene.schemas import SUSPICIOUS


@dataclass(kw_only=True)
class SceneData:
    """One scene as the page shows it (directions as filed, before any review)."""

    scene: Scene
    images: pd.DataFrame  # indexed by image_id: local_path, direction
    pairs: pd.DataFrame  # image_a, image_b, label, n_inliers, coverage, conflict (verified)
    suspicious: pd.DataFrame  # suspicious.parquet, the filter's verdicts
    directions: list[str]
    counts: dict[tuple[str, str], int]  # verified matches of each pair (a < b)

    def inliers(self, a: str, b: str) -> int | None:
        return self.counts.get((min(a, b), max(a, b)))


def load(scenes_dir: Path) -> dict[str, SceneData]:
    """Every mined scene under ``scenes_dir``; one without the filter's verdicts
    (``suspicious.parquet``) is an error."""
    if not scenes_dir.is_dir():
        raise UsageError(f"{scenes_dir} is not a folder of scene folders")
    out = {}
    for folder in sorted(p for p in scenes_dir.iterdir() if p.is_dir()):
        scene = Scene(folder)
        if not scene.pairs.is_file():
            continue
        if not scene.suspicious.is_file():
            raise UsageError(
                f"{folder}: no suspicious.parquet to review; run doppel-data "
                f"mine-pairs {folder} (or doppel-data filter {folder})"
            )
        out[scene.name] = _scene(scene)
    if not out:
        raise UsageError(
            f"{scenes_dir}: no mined scene (pairs.parquet); run doppel-data "
            "mine-pairs on its scene folders first"
        )
    return out


def _scene(scene: Scene) -> SceneData:
    images = scene.read_images().drop_duplicates("image_id").set_index("image_id")
    pairs = scene.read_pairs()
    pairs = pairs[pairs["verified"]]
    for column in ("coverage", "conflict"):  # mine-pairs' evidence; NaN for adopted pairs
        if column not in pairs.columns:
            pairs = pairs.assign(**{column: np.nan})
    pairs = pairs[["image_a", "image_b", "label", "n_inliers", "coverage", "conflict"]]
    suspicious = read_checked(
        scene.suspicious, SUSPICIOUS, hint=f"run doppel-data filter {scene.root}"
    )
    found = set(images["direction"].dropna())
    directions = [d for d in LABELS if d in found] or list(LABELS)
    keys = zip(pairs["image_a"], pairs["image_b"], strict=True)
    counts = dict(zip(keys, pairs["n_inliers"].astype(int).tolist(), strict=True))
    return SceneData(
        scene=scene,
        images=images,
        pairs=pairs.reset_index(drop=True),
        suspicious=suspicious,
        directions=directions,
        counts=counts,
    )


def items(data: dict[str, SceneData], n_pairs: int) -> list[dict[str, Any]]:
    """The two queues in order: flagged images, then doubtful pairs, scene by scene; items
    decided before stay in them (the page shows their decision)."""
    images, pairs = [], []
    for name, d in data.items():
        decided = decisions.read_frame(d.scene)
        images += _image_items(name, d, decided)
        pairs += _pair_items(name, d, decided, n_pairs)
    return images + pairs


def _image_items(name: str, d: SceneData, decided: pd.DataFrame) -> list[dict[str, Any]]:
    conflicts = d.scene.conflicts()  # category and geometry disagree: a person decides
    ids = doubtful(d.suspicious)
    ids += [i for i in conflicts if i not in ids]
    ids += [i for i in decided.loc[decided["kind"] == "image", "image_id"] if i not in ids]
    suspicious = d.suspicious.set_index("image_id")
    out = []
    for image_id in ids:
        if image_id not in d.images.index:
            continue
        nbrs = list(suspicious.loc[image_id, "neighbours"]) if image_id in suspicious.index else []
        out.append(
            {
                "key": f"image|{name}|{image_id}",
                "kind": "image",
                "scene": name,
                "image_id": image_id,
                "direction": _dir(d.images.loc[image_id, "direction"]),
                "directions": d.directions,
                "note": conflicts.get(image_id),
                "reason": reason(suspicious.loc[image_id])
                if image_id in suspicious.index
                else None,
                "neighbours": [
                    {
                        "image_id": n,
                        "direction": _dir(d.images.loc[n, "direction"])
                        if n in d.images.index
                        else None,
                        "n_inliers": d.inliers(image_id, n),
                    }
                    for n in nbrs
                ],
            }
        )
    return out


DOUBT_SHOWN = 0.1  # photos the filter kept but doubts this much are queued after the flagged


def doubtful(suspicious: pd.DataFrame) -> list[str]:
    """The photos to look at, most doubtful first: the flagged ones, then those the evidence
    rule kept with a doubt of at least :data:`DOUBT_SHOWN` (the misfiles it missed are
    among them)."""
    doubt = suspicious["doubt"] if "doubt" in suspicious else pd.Series(np.nan, suspicious.index)
    doubt = doubt.fillna(-1.0)
    shown = suspicious["flagged"] | (doubt >= DOUBT_SHOWN)
    order = pd.DataFrame({"flagged": suspicious["flagged"], "doubt": doubt})[shown]
    order = order.sort_values(["flagged", "doubt"], ascending=False, kind="stable")
    return list(suspicious.loc[order.index, "image_id"])


def reason(row: pd.Series) -> str:
    """The filter's evidence on an image, in words, for the person deciding: "flagged by the
    margin rule; neighbours: 4 of 5 south; matches south 312 a pair vs north 118 (score 4.1)".
    """
    nbrs = [d for d in row.get("neighbour_directions", []) if d is not None]
    parts = []
    if row.get("rule"):
        verdict = ("flagged" if row["flagged"] else "kept") + f" by the {row['rule']} rule"
        if pd.notna(row.get("doubt")):
            verdict += f" (misfiled with probability {row['doubt']:.2f})"
        parts.append(verdict)
    others = Counter(d for d in nbrs if d != row["direction"])
    if nbrs:
        top, n = others.most_common(1)[0] if others else (row["direction"], 0)
        parts.append(f"neighbours: {n} of {len(nbrs)} {top}")
    if pd.notna(row.get("own_matches")) and row.get("other_direction"):
        score = "" if pd.isna(row.get("score")) else f" (score {row['score']:.1f})"
        parts.append(
            f"matches {row['other_direction']} {row['other_matches']:.0f} a pair vs "
            f"{row['direction']} {row['own_matches']:.0f}{score}"
        )
    return "; ".join(parts)


def _pair_items(name: str, d: SceneData, decided: pd.DataFrame, n: int) -> list[dict[str, Any]]:
    p = d.pairs
    hard = p[p["label"] == 0].nlargest(n, "n_inliers")
    weak = p[p["label"] == 1].nsmallest(n, "n_inliers")
    rows: list[tuple[str, str, int | None, str]]
    rows = [
        (r.image_a, r.image_b, int(r.label), why)
        for frame, why in ((hard, "hard negative"), (weak, "weak positive"))
        for r in frame.itertuples(index=False)
    ]
    seen = {(a, b) for a, b, *_ in rows}
    for r in decided[decided["kind"] == "pair"].itertuples(index=False):
        if (r.image_a, r.image_b) not in seen:
            rows.append((r.image_a, r.image_b, None, "decided"))
    evidence = p.set_index(["image_a", "image_b"])[["coverage", "conflict"]]
    return [
        {
            "key": f"pair|{name}|{a}|{b}",
            "kind": "pair",
            "scene": name,
            "image_a": a,
            "image_b": b,
            "label": label,
            "n_inliers": d.inliers(a, b),
            **_evidence(evidence, a, b),
            "why": why,
        }
        for a, b, label, why in rows
    ]


def _evidence(evidence: pd.DataFrame, a: str, b: str) -> dict[str, float | None]:
    """Where a pair's inliers fall (coverage, conflict), None where it has no evidence."""
    key = (min(a, b), max(a, b))
    if key not in evidence.index:
        return {"coverage": None, "conflict": None}
    row = evidence.loc[key]
    return {c: None if pd.isna(row[c]) else float(row[c]) for c in ("coverage", "conflict")}


def _dir(value: Any) -> str | None:
    return value if isinstance(value, str) else None


def require_images(data: dict[str, SceneData], queue: list[dict[str, Any]]) -> None:
    """Refuse (one line, exit 2) a queue that shows an image gone from disk, naming it."""
    for it in queue:
        d = data[it["scene"]]
        ids = [
            it.get("image_id"),
            it.get("image_a"),
            it.get("image_b"),
            *(n["image_id"] for n in it.get("neighbours", [])),
        ]
        for image_id in (i for i in ids if i is not None and i in d.images.index):
            path = d.scene.root / d.images.loc[image_id, "local_path"]
            if not path.is_file():
                raise UsageError(
                    f"{path}: missing, an image of scene {it['scene']} that the "
                    "review shows; crawl or mine the scene again"
                )
