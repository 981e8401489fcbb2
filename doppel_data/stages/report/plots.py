"""The report's figures (matplotlib, PNG): histograms, PR and ROC curves, keypoints scatter."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from doppel_data.stages.report.metrics import BASELINES, scores

SCATTER_MAX = 20_000


def _save(fig, path: Path) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    # zlib level 1: a third of the default's time, the files about a fifth bigger
    fig.savefig(path, dpi=90, bbox_inches="tight", pil_kwargs={"compress_level": 1})
    plt.close(fig)
    return path.name


def histogram(df: pd.DataFrame, name: str, out: Path) -> str:
    fig, ax = plt.subplots(figsize=(6, 3.5))
    hi = max(1.0, float(np.percentile(df["n_inliers"], 99)))
    bins = np.linspace(0, hi, 40)
    for label, color, text in ((1, "tab:blue", "positives"), (0, "tab:red", "negatives")):
        ax.hist(
            df.loc[df["label"] == label, "n_inliers"].clip(upper=hi),
            bins=bins,
            alpha=0.6,
            color=color,
            label=text,
        )
    ax.set_xlabel("verified matches")
    ax.set_ylabel("pairs")
    ax.set_title(f"{name}: verified matches")
    ax.legend()
    return _save(fig, out / f"hist_{name}.png")


def curves(df: pd.DataFrame, name: str, out: Path) -> str | None:
    """PR and ROC curves of both baselines (pooled over the set's scenes)."""
    from sklearn.metrics import precision_recall_curve, roc_curve

    y = df["label"].to_numpy(int)
    if len(np.unique(y)) < 2:
        return None
    fig, (pr, roc) = plt.subplots(1, 2, figsize=(10, 4))
    for key, label in BASELINES.items():
        s = scores(df)[key]
        p, r, _ = precision_recall_curve(y, s)
        fpr, tpr, _ = roc_curve(y, s)
        pr.plot(r, p, label=label.split(":")[0])
        roc.plot(fpr, tpr, label=label.split(":")[0])
    pr.set(xlabel="recall", ylabel="precision", title=f"{name}: precision-recall")
    roc.set(xlabel="false positive rate", ylabel="true positive rate", title=f"{name}: ROC")
    roc.plot([0, 1], [0, 1], color="grey", lw=0.5)
    pr.legend()
    roc.legend()
    return _save(fig, out / f"curves_{name}.png")


def scatter(df: pd.DataFrame, name: str, out: Path, seed: int = 0) -> str:
    """Keypoints against verified matches, as in the supplement (a sample of large sets)."""
    if len(df) > SCATTER_MAX:
        df = df.sample(SCATTER_MAX, random_state=seed)
    kp = np.minimum(df["n_kp_a"], df["n_kp_b"])
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, color, text in ((1, "tab:blue", "positives"), (0, "tab:red", "negatives")):
        m = (df["label"] == label).to_numpy()
        ax.scatter(kp[m], df["n_inliers"][m], s=4, alpha=0.5, color=color, label=text)
    ax.set(
        xlabel="keypoints (image with fewer)",
        ylabel="verified matches",
        title=f"{name}: keypoints vs matches",
    )
    ax.legend()
    return _save(fig, out / f"scatter_{name}.png")


def camera_map(scene_dir: Path, scene: str, out: Path) -> str | None:
    """A geo-paired scene's cameras on the ground (local metres, north up, each with its
    heading) and its pairs' lines, positives and negatives in two colours; None for a scene
    that geo-pairs did not pair."""
    from doppel_data.labels.poses import local_metres
    from doppel_data.scene.files import read_columns

    geo_file, images_file = scene_dir / "geo_pairs.parquet", scene_dir / "images.parquet"
    if not (geo_file.is_file() and images_file.is_file()):
        return None
    geo = pd.read_parquet(geo_file, columns=["path_a", "path_b", "label"])
    cams = read_columns(images_file, ["local_path", "camera_lat", "camera_lon", "camera_heading"])
    cams = cams.dropna().drop_duplicates("local_path").reset_index(drop=True)
    if cams.empty:
        return None
    xy = local_metres(cams["camera_lat"].to_numpy(), cams["camera_lon"].to_numpy())
    at = {p: k for k, p in enumerate(cams["local_path"])}
    fig, ax = plt.subplots(figsize=(6, 6))
    for label, colour, name in ((1, "tab:green", "positive"), (0, "tab:red", "negative")):
        rows = geo[geo["label"] == label]
        ends = [(at[a], at[b]) for a, b in zip(rows["path_a"], rows["path_b"], strict=True)
                if a in at and b in at]  # fmt: skip
        for n, (i, j) in enumerate(ends):
            ax.plot(*xy[[i, j]].T, color=colour, lw=0.6, alpha=0.5, label=name if n == 0 else None)
    heading = np.radians(cams["camera_heading"].to_numpy(float))
    ax.quiver(xy[:, 0], xy[:, 1], np.sin(heading), np.cos(heading), angles="xy", width=0.004)
    ax.scatter(xy[:, 0], xy[:, 1], s=12, color="black", zorder=3)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{scene}: {len(cams)} cameras, {len(geo)} candidate pairs")
    if len(geo):
        ax.legend(loc="best", fontsize=8)
    return _save(fig, out / f"{scene}_camera_map.png")


def label_noise(per_scene: dict[str, dict], out: Path) -> str | None:
    """Each scene's estimated share of wrong labels against the true one (scenes that know
    their truth: synth, the benchmark's): how far the card's estimate can be trusted."""
    points = [
        (d["true_wrong"], d["estimated_wrong"])
        for d in per_scene.values()
        if d.get("true_wrong") is not None and d.get("estimated_wrong") is not None
    ]
    if not points:
        return None
    truth, estimate = (100 * np.array(v) for v in zip(*points, strict=True))
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    top = max(1.0, float(truth.max()), float(estimate.max())) * 1.05
    ax.plot([0, top], [0, top], color="grey", lw=0.5)
    ax.scatter(truth, estimate, s=12)
    ax.set(
        xlabel="true wrong labels (% of written pairs)",
        ylabel="estimated (%)",
        title="wrong labels per scene: estimate vs truth",
        xlim=(0, top),
        ylim=(0, top),
    )
    return _save(fig, out / "label_noise.png")
