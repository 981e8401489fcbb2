"""Draws docs/geo-pairs.png, the pose rule's three cases: ``python docs/figures/geo_rule.py``."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Wedge

from doppel_data.labels.poses import PoseRule, verdict

RULE = PoseRule()
CASES = [
    ("positive: 6 m apart, 15° turn,\ncones overlap", [(0, 0, 10), (6, 1, 25)]),
    ("negative: back to back,\n3 m apart", [(0, 0, 0), (1, -3, 180)]),
    ("negative: facing each other\nacross a 20 m street", [(0, 0, 0), (4, 20, 180)]),
]
NAMES = {1: "positive", 0: "negative", -1: "no pair"}


def main() -> None:
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.4))
    for ax, (title, cams) in zip(axes, CASES, strict=True):
        for (x, y, h), colour in zip(cams, ("tab:blue", "tab:orange"), strict=True):
            # matplotlib's angles run counter-clockwise from east; headings clockwise from north
            mid = 90 - h
            ax.add_patch(Wedge((x, y), RULE.depth / 3, mid - 30, mid + 30, alpha=0.25,
                               color=colour))  # fmt: skip
            ax.plot(x, y, "o", color=colour)
            ax.arrow(x, y, 4 * np.sin(np.radians(h)), 4 * np.cos(np.radians(h)),
                     head_width=1, color=colour)  # fmt: skip
        a, b = np.array([cams[0][:2]]), np.array([cams[1][:2]])
        label, overlap = verdict(a, [cams[0][2]], [60], b, [cams[1][2]], [60], RULE)
        said = NAMES[int(label[0])]
        if label[0] == 1:
            said += f" (cones share {overlap[0]:.0%})"
        ax.set_title(f"{title}\nrule: {said}")
        ax.set_xlim(-22, 28)
        ax.set_ylim(-24, 26)
        ax.set_aspect("equal")
        ax.set_xlabel("east (m)")
    axes[0].set_ylabel("north (m)")
    fig.text(0.5, -0.02, "cones drawn to a third of --depth (60 m); fov 60°", ha="center")
    out = Path(__file__).resolve().parents[1] / "geo-pairs.png"
    fig.savefig(out, dpi=80, bbox_inches="tight")
    print(out)


if __name__ == "__main__":
    main()
