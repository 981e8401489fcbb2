"""Direction labels of file pages: the categories they are filed under, and overrides."""

from __future__ import annotations

import csv
from pathlib import Path

from doppel_data.errors import UsageError
from doppel_data.labels.directions import LABELS
from doppel_data.web.names import category_title


def read_overrides(path: Path | None) -> dict[str, str | None]:
    """``category,direction`` rows; an empty direction (or "none") removes a label."""
    if path is None:
        return {}
    if not path.is_file():
        raise UsageError(f"--directions {path}: no such file")
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (UnicodeDecodeError, csv.Error) as e:
        raise UsageError(f"--directions {path}: not a UTF-8 CSV file ({e})") from None
    out: dict[str, str | None] = {}
    for n, row in enumerate(rows, 1):
        if not row or row[0].startswith("#") or row[0].strip().lower() == "category":
            continue
        label = (row[1] if len(row) > 1 else "").strip().lower() or None
        if label == "none":
            label = None
        if label is not None and label not in LABELS:
            raise UsageError(f"{path}:{n}: unknown direction {label!r}; use one of {LABELS}")
        out[category_title(row[0]).removeprefix("Category:")] = label
    return out


def image_labels(
    files: dict[int, dict], members: dict[int, list[int]], cats: dict[int, dict]
) -> dict[int, tuple[str | None, str | None]]:
    """Label and rule per file page; a photo reached under two labels (even as the same
    bytes under another title) gets none."""
    by_page: dict[int, dict[str, str]] = {}
    for pid in files:
        found: dict[str, str] = {}
        for cid in sorted(members.get(pid, []), key=lambda c: cats[c]["title"]):
            c = cats[cid]
            if c["label"]:
                found.setdefault(c["label"], f"{c['title']}: {c['rule']}")
        by_page[pid] = found
    by_sha1: dict[str, dict[str, str]] = {}
    for pid, info in files.items():
        sha1 = imageinfo(info).get("sha1")
        if sha1:
            for label, rule in by_page[pid].items():
                by_sha1.setdefault(sha1, {}).setdefault(label, rule)
    out: dict[int, tuple[str | None, str | None]] = {}
    for pid, info in files.items():
        sha1 = imageinfo(info).get("sha1")
        found = by_sha1.get(sha1, by_page[pid]) if sha1 else by_page[pid]
        if len(found) == 1:
            out[pid] = next(iter(found.items()))
        elif found:
            out[pid] = (None, "conflicting labels: " + "; ".join(found.values()))
        else:
            out[pid] = (None, None)
    return out


def imageinfo(info: dict) -> dict:
    return (info.get("imageinfo") or [{}])[0]
