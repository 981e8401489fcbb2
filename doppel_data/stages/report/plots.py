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


MAP_WIDTH_IN = 10.0  # inches of the camera map's plot at the report's 90 dpi: 900 px
MAP_MIN_ASPECT = 1 / 2.5  # the plot at least this tall for its width, whatever the extent
MAP_MAX_ASPECT = 1.2  # and at most this tall (a scene longer north-south is widened)
MAP_LINES_MAX = 2_000  # more pairs than this are drawn as a density, not as lines
MAP_ARROWS_MAX = 300  # more cameras than this are points, without their heading arrows


def camera_map(scene_dir: Path, scene: str, out: Path) -> str | None:
    """A geo-paired scene's cameras on the ground (local metres, north up, each with its
    heading) and its pairs, positives and negatives in two colours; None for a scene that
    geo-pairs did not pair."""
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
    known = geo["path_a"].isin(at) & geo["path_b"].isin(at)
    geo = geo[known]
    ends = np.c_[geo["path_a"].map(at).to_numpy(int), geo["path_b"].map(at).to_numpy(int)]
    title = f"{scene}: {len(cams)} cameras, {len(geo)} candidate pairs"
    fig = camera_figure(xy, cams["camera_heading"].to_numpy(float), ends, geo["label"], title)
    return _save(fig, out / f"{scene}_camera_map.png")


def camera_figure(
    xy: np.ndarray, heading: np.ndarray, ends: np.ndarray, labels: pd.Series, title: str
) -> plt.Figure:
    """The camera map: a plot :data:`MAP_WIDTH_IN` wide and at least :data:`MAP_MIN_ASPECT`
    as tall (a 24 m by 3 m street is not a strip), the legend to its right, outside the
    cameras, a scale bar in metres and north marked in a band below them. Pairs are lines,
    or a density where there are more than :data:`MAP_LINES_MAX`; cameras are arrows of
    their heading, or points where there are more than :data:`MAP_ARROWS_MAX`."""
    (x0, y0), (x1, y1) = xy.min(axis=0), xy.max(axis=0)
    span = max(x1 - x0, y1 - y0, 1.0)
    height = y1 - y0 + 0.1 * span
    width = max(x1 - x0 + 0.1 * span, height / MAP_MAX_ASPECT)  # a north-south street too
    x0, x1 = (x0 + x1 - width) / 2, (x0 + x1 + width) / 2
    height = max(height, MAP_MIN_ASPECT * width)
    band = 0.2 * height  # below the cameras: the scale bar and the north arrow
    mid = (y0 + y1) / 2
    y0, y1 = mid - height / 2 - band, mid + height / 2
    plot_h = MAP_WIDTH_IN * (y1 - y0) / width
    fig, ax = plt.subplots(figsize=(MAP_WIDTH_IN + 2.5, plot_h + 1.2))
    label = labels.to_numpy(int)
    if len(ends) > MAP_LINES_MAX:
        _pair_density(ax, xy, ends, (x0, x1, y0, y1))
    else:
        for value, colour, name in ((1, "tab:green", "positive"), (0, "tab:red", "negative")):
            for n, (i, j) in enumerate(ends[label == value]):
                ax.plot(*xy[[i, j]].T, color=colour, lw=0.6, alpha=0.5,
                        label=f"{name} pair" if n == 0 else None)  # fmt: skip
    if len(xy) <= MAP_ARROWS_MAX:
        rad = np.radians(heading)
        ax.quiver(xy[:, 0], xy[:, 1], np.sin(rad), np.cos(rad), angles="xy", width=0.003,
                  label="camera heading")  # fmt: skip
        ax.scatter(xy[:, 0], xy[:, 1], s=12, color="black", zorder=3, label="camera")
    else:  # thousands of arrows are one black blot: the cameras as points
        ax.scatter(xy[:, 0], xy[:, 1], s=2, color="black", alpha=0.5, zorder=3, label="camera")
    ax.set(xlim=(x0, x1), ylim=(y0, y1), xlabel="east (m)", ylabel="north (m)", title=title)
    ax.set_aspect("equal", adjustable="box")
    _scale_bar(ax, x0, width, y0 + band / 2)
    north = x1 - 0.04 * width
    ax.annotate("", xy=(north, y0 + 0.62 * band), xytext=(north, y0 + 0.1 * band),
                arrowprops={"arrowstyle": "-|>", "color": "black"})  # fmt: skip
    ax.text(north, y0 + 0.64 * band, "N", ha="center", va="bottom", fontweight="bold")
    ax.axhline(y0 + band, color="grey", lw=0.4)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=8)
    return fig


def _scale_bar(ax: plt.Axes, x0: float, width: float, y: float) -> None:
    """A bar of a round length (1, 2 or 5 times a power of ten metres, about a fifth of the
    plot's width) with its length written under it."""
    target = width / 5
    power = 10 ** np.floor(np.log10(target))
    length = max(m * power for m in (1, 2, 5) if m * power <= target)
    start = x0 + 0.04 * width
    ax.plot([start, start + length], [y, y], color="black", lw=3, solid_capstyle="butt")
    at = (start + length / 2, y)
    ax.annotate(f"{length:g} m", at, xytext=(0, -4), textcoords="offset points", ha="center",
                va="top", fontsize=9)  # fmt: skip


def _pair_density(ax: plt.Axes, xy: np.ndarray, ends: np.ndarray, box: tuple) -> None:
    """Where the pairs run: each pair's segment sampled at 16 points, counted on a 200-cell
    grid across, shown in shades (a collection's thousands of lines would be one blot)."""
    t = np.linspace(0, 1, 16)[:, None, None]
    points = (xy[ends[:, 0]] * (1 - t) + xy[ends[:, 1]] * t).reshape(-1, 2)
    x0, x1, y0, y1 = box
    cells = 200
    rows = max(int(cells * (y1 - y0) / (x1 - x0)), 1)
    counts, _, _ = np.histogram2d(points[:, 1], points[:, 0], bins=(rows, cells),
                                  range=((y0, y1), (x0, x1)))  # fmt: skip
    shown = np.ma.masked_equal(counts, 0)
    ax.imshow(shown, origin="lower", extent=(x0, x1, y0, y1), cmap="Blues", alpha=0.8,
              aspect="auto")  # fmt: skip
    ax.plot([], [], color="tab:blue", lw=4, label=f"pairs ({len(ends):,}), as a density")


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
