"""Stage 5, ``doppel-data report``: look at a dataset before training on it.

Writes ``REPORT_DIR/index.html`` (self-contained: relative links to PNGs, no network),
``report.json`` (every number the page shows) and ``report.md``, with plots in ``plots/`` and
sheets of pairs in ``sheets/``.
"""

from __future__ import annotations

import html
import logging
from pathlib import Path
from typing import Any

import pandas as pd

from doppel_data.errors import UsageError
from doppel_data.labels.landmarks import read_landmarks
from doppel_data.progress import progress_bar
from doppel_data.publish.manifest import SETS, read_manifest, require_images
from doppel_data.scene import markers
from doppel_data.scene.files import write_bytes_atomic, write_json
from doppel_data.stages.report import labels, match_metrics, paper, plots, sheets
from doppel_data.stages.report.config import ReportConfig
from doppel_data.stages.report.metrics import summarize

log = logging.getLogger(__name__)

# what the report reads of a manifest (not the ids, hashes and absolute paths of every pair)
COLUMNS = [
    "pair_id",
    "split",
    "set",
    "scene",
    "image_a",
    "image_b",
    "path_a",
    "path_b",
    "label",
    "n_raw_matches",
    "n_inliers",
    "n_kp_a",
    "n_kp_b",
    "source",
    "flipped",
]


def load(manifest_dir: Path) -> dict[str, pd.DataFrame]:
    """The sets of a manifest folder that split finished writing."""
    if manifest_dir.is_dir() and markers.read(manifest_dir, "split") is None:
        raise UsageError(
            f"{manifest_dir}: split did not finish here (no done marker); run "
            f"doppel-data split --out {manifest_dir}"
        )
    sets = {}
    for s in SETS:
        path = manifest_dir / f"{s}.parquet"
        if path.is_file():
            sets[s] = read_manifest(manifest_dir, s, columns=COLUMNS)
    if not sets:
        raise UsageError(f"{manifest_dir}: no manifest parquet files; run `doppel-data split`")
    return sets


def paper_names(manifest_dir: Path) -> dict[str, str]:
    """Our scene -> the paper's scene, from the ``paper_name`` column of the landmark list
    split copied beside the manifests, else of the list the package ships."""
    listed = manifest_dir / "landmarks.csv"
    rows = read_landmarks(listed if listed.is_file() else None)
    return {r["scene"]: r["paper_name"] for r in rows if r.get("paper_name")}


_NO_TEST = pd.DataFrame(columns=["pair_id", "scene", "label"])


def run(config: ReportConfig, out_dir: Path) -> Path:
    """Compute, plot and write the report; returns ``index.html``."""
    sets = {k: v for k, v in load(config.manifest_dir).items() if len(v)}
    if not sets:
        raise UsageError(f"{config.manifest_dir}: every set is empty; nothing to report")
    require_images(config.manifest_dir, sets)
    report = summarize(sets)
    names = paper_names(config.manifest_dir)
    report["matchers"] = match_metrics.baselines(
        config.manifest_dir, sets.get("test", _NO_TEST), names
    )
    report["paper"] = paper.compare(report, names)
    figures: dict[str, dict[str, str | None]] = {}
    data_root = config.manifest_dir / "data"
    with progress_bar("plotting", total=len(sets)) as advance:
        for name, df in sets.items():
            figures[name] = {
                "histogram": plots.histogram(df, name, out_dir / "plots"),
                "curves": plots.curves(df, name, out_dir / "plots"),
                "scatter": plots.scatter(df, name, out_dir / "plots", config.seed),
                "hard_negatives": sheets.pair_sheet(
                    _extreme(df, 0, config.sheet_pairs, largest=True),
                    data_root,
                    f"{name}: negatives with the most verified matches (hardest doppelgangers)",
                    out_dir / "sheets" / f"hard_negatives_{name}.png",
                ),
                "weak_positives": sheets.pair_sheet(
                    _extreme(df, 1, config.sheet_pairs, largest=False),
                    data_root,
                    f"{name}: positives with the fewest verified matches",
                    out_dir / "sheets" / f"weak_positives_{name}.png",
                ),
            }
            advance(1)
    scenes = sorted(set().union(*(df["scene"] for df in sets.values())))
    flagged = sheets.flagged_sheet(data_root, scenes, out_dir / "sheets" / "flagged.png")
    report["figures"] = {
        name: {
            k: f"plots/{v}" if k in ("histogram", "curves", "scatter") else f"sheets/{v}"
            for k, v in figs.items()
            if v
        }
        for name, figs in figures.items()
    }
    report["figures"]["flagged"] = f"sheets/{flagged}" if flagged else None
    report["labels"] = labels.labels(data_root, scenes, sets)
    write_json(out_dir / "report.json", report)
    write_bytes_atomic(out_dir / "report.md", markdown(report).encode())
    index = out_dir / "index.html"
    write_bytes_atomic(index, page(report).encode())
    log.info(
        "report of %s pairs in %d sets: %s", f"{report['totals']['pairs']:,}", len(sets), index
    )
    return index


def _extreme(df: pd.DataFrame, label: int, n: int, *, largest: bool) -> pd.DataFrame:
    """The n pairs of a label with the most (or fewest) inliers, without copying the rest."""
    inliers = df.loc[df["label"] == label, "n_inliers"]
    chosen = inliers.nlargest(n) if largest else inliers.nsmallest(n)
    return df.loc[chosen.index]


def _fmt(v) -> str:
    if v is None:
        return "undefined (one label)"
    return f"{v:,}" if isinstance(v, int) else f"{v:.1f}"


Table = tuple[str, list[str], list[list[str]]]  # title, header, rows of cells
SCENE_HEAD = [
    "split",
    "paper scene",
    "our scene",
    "status",
    "pairs",
    "mean",
    "paper mean",
    "p95",
    "paper p95",
    "#matches AP",
    "paper #matches AP",
    "%matches AP",
    "paper %matches AP",
]


def _cell(v) -> str:
    return "-" if v is None else _fmt(v)


def _scene_cells(r: dict) -> list[str]:
    return [
        r["split"],
        r["paper_name"] or "-",
        r["scene"] or "-",
        r["status"],
        _fmt(r["pairs"]),
        *(
            _cell(r.get(k))
            for k in (
                "mean",
                "paper_mean",
                "p95",
                "paper_p95",
                "ap_matches",
                "paper_ap_matches",
                "ap_ratio",
                "paper_ap_ratio",
            )
        ),
    ]


def tables(report: dict) -> list[Table]:
    """Every table of the report as cells, rendered by both the HTML and markdown writers."""
    cols = ["images", "pairs", "positives", "negatives", "mean_matches", "p95_matches"]
    cmp = report["paper"]
    out: list[Table] = [
        (
            "Totals beside the paper's",
            ["", "ours", "paper"],
            [[r["figure"], _fmt(r["ours"]), f"{r['paper']:,}"] for r in cmp["totals"]],
        )
    ]
    out.append(
        (
            "Scenes beside the paper's (verified matches per pair; AP of the SIFT baselines)",
            SCENE_HEAD,
            [_scene_cells(r) for r in cmp["scenes"]],
        )
    )
    if report.get("matchers"):
        out.append(_matchers_table(report["matchers"]))
    if report.get("labels"):
        out.append(_labels_table(report["labels"]))
    for name, s in report["sets"].items():
        rows = [
            [scene, *(_fmt(row[c]) if row[c] is not None else "-" for c in cols)]
            for scene, row in [*s["scenes"].items(), ("all", s["totals"])]
        ]
        out.append((f"Set {name}", ["scene", *cols], rows))
        b = s["baselines"]
        if b:
            paper = report["paper_baselines"]
            head = [
                "baseline",
                "AP (mean of scenes)",
                "ROC AUC (mean)",
                "AP pooled",
                "ROC AUC pooled",
                "paper AP",
                "paper ROC AUC",
            ]
            rows = [
                [
                    report["baseline_definitions"][key],
                    _fmt(v["ap_mean"]),
                    _fmt(v["roc_auc_mean"]),
                    _fmt(v["ap_pooled"]),
                    _fmt(v["roc_auc_pooled"]),
                    str(paper[key]["ap"]),
                    str(paper[key]["roc_auc"]),
                ]
                for key, v in b.items()
            ]
            out.append(
                (
                    f"Baselines on {name} ({b['matches']['scenes_scored']} scenes with both "
                    "labels; near 100 means easy negatives)",
                    head,
                    rows,
                )
            )
    return out


def _matchers_table(per_matcher: dict[str, Any]) -> Table:
    head = [
        "matcher",
        "#matches AP",
        "paper #matches AP",
        "%matches AP",
        "paper %matches AP",
        "#matches ROC AUC",
        "%matches ROC AUC",
        "scenes",
    ]
    rows = []
    for name, b in per_matcher.items():
        mean, p = b["mean"] or {}, b["paper"]
        rows.append(
            [
                name if b["mean"] else f"{name} (paper only)",
                _cell(mean.get("ap_matches")),
                _cell(p["ap_matches"]),
                _cell(mean.get("ap_ratio")),
                _cell(p["ap_ratio"]),
                _cell(mean.get("roc_auc_matches")),
                _cell(mean.get("roc_auc_ratio")),
                _fmt(len(b["per_scene"])),
            ]
        )
    return (
        "Baselines by matcher on the test set (mean over scenes; confidence > 0.8, "
        "F-matrix RANSAC 3 px)",
        head,
        rows,
    )


def _labels_table(per_scene: dict[str, dict[str, Any]]) -> Table:
    head = [
        "scene",
        "images",
        *labels.SOURCES,
        "agreement",
        "unlabelled by geometry",
        "flagged",
        "kept by geometry",
        "pairs it kept",
    ]
    rows = [
        [
            scene,
            _fmt(d["images"]),
            *(_fmt(d[k]) for k in labels.SOURCES),
            "-" if d["agreement"] is None else f"{100 * d['agreement']:.1f}%",
            "; ".join(f"{k} {v}" for k, v in d["unlabelled"].items()) or "-",
            _fmt(d["flagged"]),
            _fmt(d["kept_by_geometry"]),
            ", ".join(f"{s} {n}" for s, n in d["pairs_kept"].items() if n) or "-",
        ]
        for scene, d in per_scene.items()
    ]
    return (
        "Labels by source (agreement: geometry agrees with the category where both exist)",
        head,
        rows,
    )


def markdown(report: dict) -> str:
    parts = ["# Dataset report", ""]
    for title, head, rows in tables(report):
        lines = [head, ["---"] * len(head), *rows]
        parts += [f"## {title}", "", *("| " + " | ".join(r) + " |" for r in lines), ""]
    for name, figs in report["figures"].items():
        if isinstance(figs, dict):
            parts += [f"![{k} {name}]({v})" for k, v in figs.items()]
    if report["figures"].get("flagged"):
        parts.append(f"![flagged images]({report['figures']['flagged']})")
    return "\n".join(parts) + "\n"


def _table_html(head: list[str], rows: list[list[str]]) -> str:
    th = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows
    )
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def page(report: dict) -> str:
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>Dataset report</title>",
        "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;"
        "margin-bottom:1.5em}td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}"
        "img{max-width:100%;display:block;margin:1em 0}</style></head><body>",
        "<h1>Dataset report</h1>",
    ]
    for title, head, rows in tables(report):
        parts += [f"<h2>{html.escape(title)}</h2>", _table_html(head, rows)]
    for name, figs in report["figures"].items():
        if not isinstance(figs, dict):
            continue
        parts.append(f"<h2>Figures: {html.escape(name)}</h2>")
        parts += [
            f"<img src='{html.escape(v)}' alt='{html.escape(k)} {html.escape(name)}'>"
            for k, v in figs.items()
        ]
    if report["figures"].get("flagged"):
        parts += [
            "<h2>Images flagged by the KNN filter</h2>",
            f"<img src='{report['figures']['flagged']}' alt='flagged images'>",
        ]
    parts.append("</body></html>")
    return "\n".join(parts)
