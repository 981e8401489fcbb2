"""Stage 5, ``doppel-data report``: look at a dataset before training on it.

Writes ``REPORT_DIR/index.html`` (self-contained: relative links to PNGs, no network),
``report.json`` (every number the page shows) and ``report.md``, with plots in ``plots/`` and
sheets of pairs in ``sheets/``.
"""

from __future__ import annotations

import html
import json
import logging
from importlib import resources
from pathlib import Path
from string import Template
from typing import Any

import pandas as pd

from doppel_data.errors import UsageError
from doppel_data.paper import paper_names
from doppel_data.progress import progress_bar
from doppel_data.publish.manifest import TEST, read_sets, require_images
from doppel_data.scene.files import write_bytes_atomic, write_json
from doppel_data.scoring import evaluation
from doppel_data.scoring import tables as score_tables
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
    """The sets of a manifest folder that split finished writing, the columns shown."""
    return read_sets(manifest_dir, COLUMNS)


_NO_TEST = pd.DataFrame(columns=["pair_id", "scene", "label"])


def run(config: ReportConfig, out_dir: Path) -> Path:
    """Compute, plot and write the report; returns ``index.html``."""
    sets = {k: v for k, v in load(config.manifest_dir).items() if len(v)}
    if not sets:
        raise UsageError(f"{config.manifest_dir}: every set is empty; nothing to report")
    require_images(config.manifest_dir, sets)
    scored = _predictions(config, sets)  # checked before anything is written
    report = summarize(sets)
    if scored is not None:
        report["predictions"] = scored
    names = paper_names(config.manifest_dir)
    report["matchers"] = match_metrics.baselines(
        config.manifest_dir, sets.get(TEST, _NO_TEST), names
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
    maps = {s: plots.camera_map(data_root / "scenes" / s, s, out_dir / "maps") for s in scenes}
    if any(maps.values()):  # geo-paired scenes: where their cameras stood
        report["figures"]["camera maps"] = {s: f"maps/{m}" for s, m in maps.items() if m}
    report["figures"]["flagged"] = f"sheets/{flagged}" if flagged else None
    report["labels"] = labels.labels(data_root, scenes, sets)
    card = json.loads((config.manifest_dir / "card.json").read_text())
    report["filter"] = labels.filtered(data_root, scenes, sets, card.get("label_noise", {}))
    noise_plot = plots.label_noise(report["filter"], out_dir / "plots")
    report["figures"]["label noise"] = {"estimate": f"plots/{noise_plot}"} if noise_plot else None
    write_json(out_dir / "report.json", report)
    write_bytes_atomic(out_dir / "report.md", markdown(report).encode())
    index = out_dir / "index.html"
    write_bytes_atomic(index, page(report).encode())
    log.info(
        "report of %s pairs in %d sets: %s", f"{report['totals']['pairs']:,}", len(sets), index
    )
    return index


def _predictions(config: ReportConfig, sets: dict[str, pd.DataFrame]) -> dict | None:
    """``--predictions`` scored on the test set as evaluate scores them, or None."""
    if not config.predictions:
        return None
    if TEST not in sets:
        raise UsageError(f"{config.manifest_dir}: no test set to score --predictions on")
    request = evaluation.Request(
        manifest=config.manifest_dir,
        set=TEST,
        pairs=sets[TEST],
        files=list(config.predictions),
        order=config.order,
    )
    return evaluation.evaluate(request).report


def _extreme(df: pd.DataFrame, label: int, n: int, *, largest: bool) -> pd.DataFrame:
    """The n pairs of a label with the most (or fewest) inliers, without copying the rest."""
    inliers = df.loc[df["label"] == label, "n_inliers"]
    chosen = inliers.nlargest(n) if largest else inliers.nsmallest(n)
    return df.loc[chosen.index]


def _fmt(v) -> str:
    if v is None:
        return "undefined (one label)"
    return f"{v:,}" if isinstance(v, int) else f"{v:.1f}"


# title, header, rows of cells; a fourth item, True, folds the table on the page
Table = tuple[str, list[str], list[list[str]]] | tuple[str, list[str], list[list[str]], bool]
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
    """Every table of the report as cells, rendered by both the HTML and markdown writers:
    the dataset's own sets first, then its matchers and labels, then the paper's figures."""
    out: list[Table] = []
    for name, s in report["sets"].items():
        out += _set_tables(report, name, s)
    if report.get("matchers"):
        out.append(_matchers_table(report["matchers"]))
    if report.get("labels"):
        out.append(_labels_table(report["labels"]))
    if report.get("filter"):
        out.append(_filter_table(report["filter"]))
    if report.get("predictions"):
        head, rows = score_tables.ap_table(report["predictions"])
        title = (
            "Predictions on the test set: AP in points with 95% bootstrap intervals, beside "
            "the baselines and the paper's per-scene AP (doppel-data evaluate computes the same)"
        )
        out.append((title, head, rows))
    return out + _paper_tables(report["paper"])


def _paper_tables(cmp: dict[str, Any]) -> list[Table]:
    """Totals and scenes beside the paper's. When most of the paper's scenes are missing
    (a small or partial build), the scenes present lead and the missing ones are folded."""
    totals = (
        "Totals beside the paper's",
        ["", "ours", "paper"],
        [[r["figure"], _fmt(r["ours"]), f"{r['paper']:,}"] for r in cmp["totals"]],
    )
    title = "Scenes beside the paper's (verified matches per pair; AP of the SIFT baselines)"
    missing = [r for r in cmp["scenes"] if r["status"] == "missing"]
    if 2 * len(missing) <= len(cmp["scenes"]):
        return [totals, (title, SCENE_HEAD, [_scene_cells(r) for r in cmp["scenes"]])]
    present = [r for r in cmp["scenes"] if r["status"] != "missing"]
    n_paper = sum(1 for r in cmp["scenes"] if r["paper_name"])
    return [
        totals,
        (title, SCENE_HEAD, [_scene_cells(r) for r in present]),
        (
            f"{len(missing)} of the paper's {n_paper} scenes are not in this dataset",
            SCENE_HEAD,
            [_scene_cells(r) for r in missing],
            True,
        ),
    ]


def _set_tables(report: dict, name: str, s: dict[str, Any]) -> list[Table]:
    """A set's scenes with their counts, and its baselines beside the paper's."""
    cols = ["images", "pairs", "positives", "negatives", "mean_matches", "p95_matches"]
    rows = [
        [scene, *(_fmt(row[c]) if row[c] is not None else "-" for c in cols)]
        for scene, row in [*s["scenes"].items(), ("all", s["totals"])]
    ]
    out: list[Table] = [(f"Set {name}", ["scene", *cols], rows)]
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


def _filter_table(per_scene: dict[str, dict[str, Any]]) -> Table:
    rows = [
        [
            scene,
            _fmt(d["judged"]),
            _fmt(d["flagged"]),
            d["rule"],
            _share(d.get("estimated_wrong")),
            _share(d.get("true_wrong")),
        ]
        for scene, d in per_scene.items()
    ]
    return (
        "Images flagged by the mislabel filter, by rule (split leaves out their pairs), and "
        "the wrong labels left in the written pairs: estimated from the filter's doubt about "
        "each photo, and the truth where a scene knows it (synth)",
        ["scene", "judged", "flagged", "rule", "wrong labels (estimated)", "wrong labels (true)"],
        rows,
    )


def _share(v: float | None) -> str:
    return "-" if v is None else f"{v:.1%}"


def _labels_table(per_scene: dict[str, dict[str, Any]]) -> Table:
    head = [
        "scene",
        "images",
        *labels.SOURCES,
        "pairs by pose (+ / -)",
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
            _pose(d.get("pose")),
            "-" if d["agreement"] is None else f"{100 * d['agreement']:.1f}%",
            "; ".join(f"{k} {v}" for k, v in d["unlabelled"].items()) or "-",
            _fmt(d["flagged"]),
            _fmt(d["kept_by_geometry"]),
            ", ".join(f"{s} {n}" for s, n in d["pairs_kept"].items() if n) or "-",
        ]
        for scene, d in per_scene.items()
    ]
    return (
        "Labels by source. Photos: category (the direction words of its category or "
        "folder), geometry (where its camera stood, facing the landmark), both (the two "
        "agree), conflict (they disagree), review (a person's decision); agreement: geometry "
        "agrees with the category where both exist. Pairs by pose: pairs that geo-pairs "
        "labelled from the two cameras' poses (distance, turn, shared view), whatever the "
        "photos' sides",
        head,
        rows,
    )


def _pose(found: dict[str, int] | None) -> str:
    if not found:
        return "-"
    return f"{found['pairs']:,} ({found['positives']:,} / {found['negatives']:,})"


def markdown(report: dict) -> str:
    parts = ["# Dataset report", ""]
    for title, head, rows, *_ in tables(report):
        lines = [head, ["---"] * len(head), *rows]
        parts += [f"## {title}", "", *("| " + " | ".join(r) + " |" for r in lines), ""]
    for name, figs in report["figures"].items():
        if isinstance(figs, dict):
            parts += [f"![{k} {name}]({v})" for k, v in figs.items()]
    if report["figures"].get("flagged"):
        parts.append(f"![flagged images]({report['figures']['flagged']})")
    return "\n".join(parts) + "\n"


def _asset(name: str) -> str:
    return (resources.files(__package__) / "assets" / name).read_text(encoding="utf-8")


def _table_html(title: str, head: list[str], rows: list[list[str]], folded: bool) -> str:
    th = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows
    )
    table = f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"
    if folded:
        return f"<details><summary>{html.escape(title)}</summary>{table}</details>"
    return f"<h2>{html.escape(title)}</h2>{table}"


def _figures_html(report: dict) -> list[str]:
    parts = []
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
            "<h2>Images flagged by the mislabel filter</h2>",
            f"<img src='{html.escape(report['figures']['flagged'])}' alt='flagged images'>",
        ]
    return parts


def page(report: dict) -> str:
    """``index.html``: ``assets/index.html`` filled with the tables and figures."""
    parts = [_table_html(t[0], t[1], t[2], len(t) > 3 and bool(t[3])) for t in tables(report)]
    return Template(_asset("index.html")).substitute(
        style=_asset("report.css"), body="\n".join(parts + _figures_html(report))
    )
