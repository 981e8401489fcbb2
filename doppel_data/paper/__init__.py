"""The Doppelgangers paper's own figures (Cai et al., ICCV 2023), as data: what the report,
compare-paper and evaluate set beside ours.

``scenes.csv`` holds the paper's 56 named scenes (16 test, 40 training with natural
negatives): mean and 95th-percentile matches per pair, and for test scenes the AP of every
baseline and of the classifier (``ap_sift_n`` is SIFT+RANSAC #matches, ``ap_sift_pct`` its
%matches, ``ap_doppelgangers`` the classifier), in points (0 to 100).
"""

from __future__ import annotations

import csv
import io
from importlib import resources
from pathlib import Path
from typing import Any

# the 16-scene means the paper's README and Table 1 give (AP and ROC AUC, in points)
MEANS = {
    "sift_matches": {"ap": 83.4, "roc_auc": 80.2},
    "doppelgangers": {"ap": 95.2, "roc_auc": 93.8},
}


def paper_names(manifest_dir: Path) -> dict[str, str]:
    """Our scene -> the paper's scene, from the ``paper_name`` column of the landmark list
    split copied beside the manifests, else of the list the package ships."""
    from doppel_data.labels.landmarks import read_landmarks

    listed = manifest_dir / "landmarks.csv"
    rows = read_landmarks(listed if listed.is_file() else None)
    return {r["scene"]: r["paper_name"] for r in rows if r.get("paper_name")}


def scenes() -> list[dict[str, Any]]:
    """The paper's 56 named scenes, numbers as floats (None where the paper gives none)."""
    path = resources.files("doppel_data.paper") / "scenes.csv"
    rows = list(csv.DictReader(io.StringIO(path.read_text(encoding="utf-8"), newline="")))
    for row in rows:
        for k, v in row.items():
            if k.startswith(("mean_", "p95_", "ap_")) and k != "ap_table_name":
                row[k] = float(v) if v else None
    return rows
