"""What ``evaluate`` shows: the table (markdown, printed and written) and the curves."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd


def _ci(fig: dict[str, Any] | None) -> str:
    """A figure in points with its interval: ``95.2 [93.1, 97.0]``."""
    if not fig or fig.get("value") is None:
        return "-"
    if fig.get("low") is None:
        return f"{100 * fig['value']:.1f}"
    return f"{100 * fig['value']:.1f} [{100 * fig['low']:.1f}, {100 * fig['high']:.1f}]"


def _diff(fig: dict[str, Any] | None) -> str:
    if not fig or fig.get("value") is None:
        return "-"
    mark = " *" if fig["excludes_zero"] else ""
    return f"{100 * fig['value']:+.1f} [{100 * fig['low']:+.1f}, {100 * fig['high']:+.1f}]{mark}"


def ap_table(report: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Per scene, then the mean over scenes (the paper's headline) and all pairs pooled: the
    paper's AP where the scene is one of its 16, then each model's AP with its interval."""
    names = list(report["overall"])
    paper = report["paper"]
    head = ["scene", "pairs", "paper: classifier", "paper: SIFT #matches", *names]
    rows = []
    for scene, d in report["scenes"].items():
        ref = paper.get(scene, {})
        rows.append(
            [
                scene + (f" ({d['note']})" if d.get("note") else ""),
                f"{d['pairs']:,}",
                _points(ref.get("ap_doppelgangers")),
                _points(ref.get("ap_sift_n")),
                *(_ci(d["models"][n]["ap"]) for n in names),
            ]
        )
    means = report["paper_means"]
    rows.append(
        ["mean over scenes (the paper's headline)", f"{report['pairs_scored']:,}",
         _points(means["ap_doppelgangers"]) + " (16 scenes)",
         _points(means["ap_sift_n"]) + " (16 scenes)",
         *(_ci(report["mean_over_scenes"][n]["ap"]) for n in names)]
    )  # fmt: skip
    rows.append(
        ["all pairs pooled", f"{report['pairs_scored']:,}", "-", "-",
         *(_ci(report["overall"][n]["ap"]) for n in names)]
    )  # fmt: skip
    return head, rows


def markdown(report: dict[str, Any]) -> str:
    """The AP table, then ROC AUC, then each model's difference from the first."""
    names = list(report["overall"])
    lines = [
        f"# Evaluation of the {report['set']} set ({report['pairs_scored']:,} pairs; "
        f"{int(100 * report['level'])}% bootstrap intervals over {report['resamples']:,} "
        "resamples of pairs within each scene)",
        "",
        "## AP (points)",
        "",
    ]
    lines += _table(*ap_table(report))
    lines += ["", "## ROC AUC (points)", ""]
    rows = [
        [scene, f"{d['pairs']:,}", *(_ci(d["models"][n]["roc_auc"]) for n in names)]
        for scene, d in report["scenes"].items()
    ]
    rows.append(
        ["mean over scenes", "", *(_ci(report["mean_over_scenes"][n]["roc_auc"]) for n in names)]
    )
    rows.append(["all pairs pooled", "", *(_ci(report["overall"][n]["roc_auc"]) for n in names)])
    lines += _table(["scene", "pairs", *names], rows)
    if len(names) > 1:
        first = names[0]
        lines += ["", f"## Against {first} (AP points; * the interval excludes 0)", ""]
        rows = [
            [scene, *(_diff(d["differences"][n]["ap"]) for n in names[1:])]
            for scene, d in report["scenes"].items()
        ]
        diffs = report["differences"]
        rows.append(
            ["mean over scenes", *(_diff(diffs["mean_over_scenes"][n]["ap"]) for n in names[1:])]
        )
        rows.append(["all pairs pooled", *(_diff(diffs["overall"][n]["ap"]) for n in names[1:])])
        lines += _table(["scene", *(f"{n} - {first}" for n in names[1:])], rows)
        lines += [""] + [_verdict(first, n, diffs["mean_over_scenes"][n]["ap"]) for n in names[1:]]
    return "\n".join(lines) + "\n"


def _verdict(first: str, other: str, diff: dict[str, Any]) -> str:
    if diff.get("value") is None:
        return f"- {other} against {first}: no figure."
    if not diff["excludes_zero"]:
        return (
            f"- {other} against {first}: {100 * diff['value']:+.1f} AP points over scenes; the "
            "interval holds 0, so this set cannot tell them apart."
        )
    word = "beats" if diff["value"] > 0 else "trails"
    return f"- {other} {word} {first} by {100 * diff['value']:+.1f} AP points over scenes."


def _points(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(r) + " |" for r in [head, ["---"] * len(head), *rows]]


def curves(pairs: pd.DataFrame, names: list[str], matrix: np.ndarray, out: Path) -> None:
    """PR and ROC curves of every model, over the set and per scene (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.metrics import precision_recall_curve, roc_curve

    out.mkdir(parents=True, exist_ok=True)
    y = pairs["label"].to_numpy(int)
    scene = pairs["scene"].astype(str).to_numpy()
    groups = {"overall": np.ones(len(y), bool)} | {s: scene == s for s in sorted(set(scene))}
    for title, rows in groups.items():
        if len(np.unique(y[rows])) < 2:
            continue
        fig, (pr, roc) = plt.subplots(1, 2, figsize=(10, 4))
        for k, name in enumerate(names):
            p, r, _ = precision_recall_curve(y[rows], matrix[k, rows])
            fpr, tpr, _ = roc_curve(y[rows], matrix[k, rows])
            pr.plot(r, p, label=name)
            roc.plot(fpr, tpr, label=name)
        pr.set(xlabel="recall", ylabel="precision", title=f"{title}: precision-recall")
        roc.set(xlabel="false positive rate", ylabel="true positive rate", title=f"{title}: ROC")
        roc.plot([0, 1], [0, 1], color="grey", lw=0.5)
        pr.legend(fontsize=8)
        roc.legend(fontsize=8)
        fig.savefig(out / f"{title}.png", dpi=90, bbox_inches="tight")
        plt.close(fig)
