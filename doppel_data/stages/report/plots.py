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
