"""The Doppelgangers paper's own figures (Cai et al., ICCV 2023), and ours set beside them.

The paper's 56 named scenes are :func:`doppel_data.paper.scenes` (re-exported here); the
headline totals are :data:`TOTALS`. :func:`compare` turns a report's numbers into the side-by-side
rows that ``report`` shows and ``compare-paper`` checks against :data:`TOLERANCES`.
"""

from __future__ import annotations

from typing import Any

from doppel_data.paper import scenes
from doppel_data.publish.manifest import TEST, TRAIN, TRAIN_FLIP, TRAIN_MEGADEPTH

# main paper, dataset statistics (Sec. 4) and baselines (Table 1, SIFT+RANSAC on the test set)
TOTALS = {
    "images": 76_000,
    "scenes": 222,
    "pairs": 1_000_000,
    "negatives": 178_000,
    "test_scenes": 16,
    "test_pairs": 4_660,
    "train_scenes": 42,
    "train_pairs": 73_000,
    "train_flip_pairs": 92_000,
    "train_flip_scenes": 164,
    "train_megadepth_pairs": 57_000,
    "train_megadepth_scenes": 72,
}
BASELINES = {"matches": {"ap": 83.4, "roc_auc": 80.2}, "ratio": {"ap": 81.2, "roc_auc": 77.1}}
MAX_PAIRS_PER_TRAIN_SCENE = 3_000

# What compare-paper calls a difference (see docs/landmarks.md): scene counts exactly, pair
# counts within a share, per-scene match statistics within a factor, AP within points.
TOLERANCES = {"scene_count": 0, "pairs_share": 0.25, "matches_factor": 2.0, "ap_points": 10.0}


def _ratio_ok(ours: float | None, paper: float | None, factor: float) -> bool:
    if ours is None or paper is None:
        return False
    if ours <= 0 or paper <= 0:
        return ours == paper
    return max(ours / paper, paper / ours) <= factor


def scene_rows(report: dict[str, Any], names: dict[str, str]) -> list[dict[str, Any]]:
    """One row per paper scene and per scene of ours, matched by ``names`` (our scene ->
    paper name). ``status``: ``ok``; ``missing`` (no pairs of ours); ``no natural negatives``
    (a paper training scene that mining gave no negative: its flip set's numbers); ``not in
    paper`` (a scene of ours)."""
    by_paper = {v: k for k, v in names.items()}
    sets = report["sets"]
    out = []
    for p in scenes():
        ours = by_paper.get(p["paper_name"])
        set_name = "test" if p["split"] == "test" else "train"
        row = {
            "paper_name": p["paper_name"],
            "split": p["split"],
            "scene": ours,
            "paper_mean": p["mean_matches"],
            "paper_p95": p["p95_matches"],
            "paper_ap_matches": p["ap_sift_n"],
            "paper_ap_ratio": p["ap_sift_pct"],
        }
        table = _scene_table(sets, set_name, ours)
        status = "ok" if table else "missing"
        if not table and set_name == TRAIN and _scene_table(sets, TRAIN_FLIP, ours):
            set_name, status = TRAIN_FLIP, "no natural negatives"  # mined, none found
            table = _scene_table(sets, set_name, ours)
        row.update(status=status, **_ours(sets, set_name, ours, table))
        out.append(row)
    mapped = {r["scene"] for r in out if r["scene"]}
    for set_name in (TEST, TRAIN, TRAIN_FLIP):
        for scene, table in sets.get(set_name, {}).get("scenes", {}).items():
            if scene not in mapped:
                mapped.add(scene)
                figures = _ours(sets, set_name, scene, table)
                split = "test" if set_name == "test" else "train"
                out.append(
                    {
                        "paper_name": None,
                        "split": split,
                        "scene": scene,
                        "status": "not in paper",
                        **figures,
                    }
                )
    return out


def _scene_table(sets: dict[str, Any], set_name: str, scene: str | None) -> dict[str, Any] | None:
    return sets.get(set_name, {}).get("scenes", {}).get(scene) if scene else None


def _ours(
    sets: dict[str, Any], set_name: str, scene: str | None, table: dict[str, Any] | None
) -> dict[str, Any]:
    if not table:
        return {"mean": None, "p95": None, "ap_matches": None, "ap_ratio": None, "pairs": 0}
    base = sets[set_name].get("baselines") or {}
    ap = {
        k: (base.get(k, {}).get("per_scene", {}).get(scene) or {}).get("ap")
        for k in ("matches", "ratio")
    }
    return {
        "mean": table["mean_matches"],
        "p95": table["p95_matches"],
        "pairs": table["pairs"],
        "ap_matches": ap["matches"],
        "ap_ratio": ap["ratio"],
    }


def totals_rows(report: dict[str, Any]) -> list[dict[str, Any]]:
    """Our totals beside the paper's: images, scenes, pairs, negatives, each set's pairs."""
    sets, t = report["sets"], report["totals"]

    def pairs(name: str) -> int:
        return int(sets.get(name, {}).get("totals", {}).get("pairs", 0))

    def n_scenes(name: str) -> int:
        return len(sets.get(name, {}).get("scenes", {}))

    flip_scenes = set(sets.get(TRAIN_FLIP, {}).get("scenes", {}))
    ours = {
        "images": t["images"],
        "scenes": len(
            set(flip_scenes)
            | set(sets.get(TRAIN, {}).get("scenes", {}))
            | set(sets.get(TEST, {}).get("scenes", {}))
        ),
        "pairs": t["pairs"],
        "negatives": t["negatives"],
        "test_scenes": n_scenes(TEST),
        "test_pairs": pairs(TEST),
        "train_scenes": n_scenes(TRAIN),
        "train_pairs": pairs(TRAIN),
        "train_flip_pairs": pairs(TRAIN_FLIP),
        "train_flip_scenes": n_scenes(TRAIN_FLIP),
        "train_megadepth_pairs": pairs(TRAIN_MEGADEPTH),
        "train_megadepth_scenes": n_scenes(TRAIN_MEGADEPTH),
    }
    return [{"figure": k, "ours": ours[k], "paper": v} for k, v in TOTALS.items()]


def compare(report: dict[str, Any], names: dict[str, str]) -> dict[str, Any]:
    """The comparison report.json carries: scene rows, totals rows, and every difference."""
    rows, totals = scene_rows(report, names), totals_rows(report)
    return {
        "scenes": rows,
        "totals": totals,
        "tolerances": TOLERANCES,
        "differences": differences(rows, totals, report),
    }


def differences(
    rows: list[dict[str, Any]], totals: list[dict[str, Any]], report: dict[str, Any]
) -> list[str]:
    """One line per figure further from the paper's than :data:`TOLERANCES` allows."""
    tol = TOLERANCES
    out = []
    for r in totals:
        name, ours, paper = r["figure"], r["ours"], r["paper"]
        if name.endswith("_scenes") or name == "scenes":
            if abs(ours - paper) > tol["scene_count"]:
                out.append(f"{name}: {ours:,} vs paper {paper:,}")
        elif abs(ours - paper) > tol["pairs_share"] * paper:
            out.append(
                f"{name}: {ours:,} vs paper about {paper:,} "
                f"(more than {tol['pairs_share']:.0%} apart)"
            )
    for r in rows:
        label = f"{r['split']} scene {r['paper_name'] or r['scene']}"
        if r["status"] == "missing":
            out.append(f"{label}: missing (no pairs of ours)")
            continue
        if r["status"] == "no natural negatives":
            out.append(f"{label}: no natural negatives (the paper found some)")
            continue
        if r["status"] == "not in paper":
            out.append(f"{label}: not a scene of the paper")
            continue
        for key in ("mean", "p95"):
            if not _ratio_ok(r[key], r[f"paper_{key}"], tol["matches_factor"]):
                out.append(
                    f"{label}: {key} matches {r[key]} vs paper {r[f'paper_{key}']:g} "
                    f"(more than x{tol['matches_factor']:g} apart)"
                )
        for key in ("ap_matches", "ap_ratio"):
            paper = r.get(f"paper_{key}")
            if paper is None:
                continue
            if r[key] is None or abs(r[key] - paper) > tol["ap_points"]:
                out.append(
                    f"{label}: {key} AP {r[key]} vs paper {paper:g} "
                    f"(more than {tol['ap_points']:g} points apart)"
                )
    for name, b in (report.get("matchers") or {}).items():
        for key in ("ap_matches", "ap_ratio") if b.get("mean") else ():
            ours, theirs = b["mean"].get(key), b["paper"].get(key)
            if theirs is not None and (ours is None or abs(ours - theirs) > tol["ap_points"]):
                out.append(f"test mean {key} AP of {name} files: {ours} vs paper {theirs:g}")
    test = report["sets"].get(TEST, {}).get("baselines") or {}
    for key, paper in BASELINES.items():
        ours = (test.get(key) or {}).get("ap_mean")
        if ours is None or abs(ours - paper["ap"]) > tol["ap_points"]:
            out.append(f"test mean {key} AP: {ours} vs paper {paper['ap']:g}")
    return out
