"""``doppel-data discover --megascenes``: the doppelganger scenes of MegaScenes, from its
index alone.

Reads ``metadata/images_index.parquet`` (three columns, dictionary-encoded: 8.8M rows in
well under a minute) and ``categories.json``; nothing under ``images/`` or ``databases/``.
Each distinct subcategory name is labelled once by the crawl's rules (a vectorised filter
first drops the names with no direction word: :func:`doppel_data.labels.directions.
direction_words`), collections and non-photo categories excluded
(:mod:`doppel_data.labels.subjects`). A scene with two or more direction subcategories is a
candidate, ranked by the smaller of its two largest opposite sides: the negatives it can give.
"""

from __future__ import annotations

import csv
import io
import logging
import re
from pathlib import Path
from typing import Any

from doppel_data.bucket import layout, metadata
from doppel_data.bucket.roots import open_bucket
from doppel_data.labels.directions import detect, direction_words, opposite
from doppel_data.labels.subjects import excluded
from doppel_data.publish.licenses import DEFAULT_LICENSES, allowed_families, license_family
from doppel_data.scene.files import write_bytes_atomic
from doppel_data.stages.discover.config import DiscoverConfig
from doppel_data.web.names import slug

log = logging.getLogger(__name__)

READ = ("cat", "subcat", "license_short_name")
COLUMNS = [
    "scene",
    "category",
    "split",
    "source",
    "megascenes_id",
    "labelled_subcategories",
    "files_per_direction",
    "directions",
    "has_opposite",
    "opposite_files",
    "images",
    "license_ok_share",
]


def subcategory_labels(names: list[str]) -> dict[str, str]:
    """Subcategory name -> direction, for the names that carry one."""
    import pyarrow as pa
    import pyarrow.compute as pc

    words = "|".join(re.escape(w) for w in direction_words())
    folded = pc.utf8_lower(
        pc.replace_substring_regex(pc.utf8_normalize(pa.array(names), "NFKD"), r"\p{Mn}", "")
    )
    maybe = pc.match_substring_regex(folded, rf"(?:^|[^\p{{L}}\p{{N}}])(?:{words})")
    out = {}
    for name, hit in zip(names, maybe.to_pylist(), strict=True):
        if not hit:
            continue
        text = name.replace("_", " ")
        label = detect(text).label
        if label and not excluded(text):
            out[name] = label
    return out


def _licensed(frame: Any) -> dict[str, float]:
    """Scene -> share of its photos whose license the default rule allows."""
    allowed = allowed_families(DEFAULT_LICENSES)
    counts = frame.groupby(["cat", "license_short_name"], observed=True).size()
    names = counts.index.get_level_values(1)
    ok = [license_family(n) in allowed for n in names]
    good = counts[ok].groupby(level=0, observed=True).sum()
    total = counts.groupby(level=0, observed=True).sum()
    return (good.reindex(total.index, fill_value=0) / total).to_dict()


def describe(cat: str, files: dict[str, int], n_subcats: int) -> dict[str, Any]:
    labels = sorted(files)
    sides = [min(files[a], files[opposite(a)]) for a in labels if opposite(a) in files]
    return {
        "scene": slug(cat),
        "category": cat,
        "split": "",
        "source": "megascenes",
        "labelled_subcategories": n_subcats,
        "files_per_direction": ";".join(f"{k}:{files[k]}" for k in labels),
        "directions": ";".join(labels),
        "has_opposite": bool(sides),
        "opposite_files": max(sides, default=0),
    }


def run(config: DiscoverConfig, out: Path) -> Path:
    """Write the candidates CSV; returns its path."""
    import pyarrow.parquet as pq

    root = open_bucket(config)
    ids = metadata.read_categories(root.cached(layout.CATEGORIES))
    index = root.cached(layout.INDEX)
    metadata.check_index(index, READ)
    frame = pq.read_table(index, columns=list(READ), read_dictionary=list(READ)).to_pandas()
    per_sub = frame.groupby(["cat", "subcat"], observed=True).size()
    labels = subcategory_labels([str(n) for n in frame["subcat"].cat.categories])
    images = frame.groupby("cat", observed=True).size().to_dict()
    licensed = _licensed(frame)
    scenes: dict[str, dict[str, int]] = {}
    n_subcats: dict[str, int] = {}
    cats, subs = (per_sub.index.get_level_values(k).astype(str) for k in (0, 1))
    keep = subs.isin(list(labels)) & (subs != cats)  # the main category is not a side
    for cat, sub, n in zip(cats[keep], subs[keep], per_sub.to_numpy()[keep], strict=True):
        files = scenes.setdefault(cat, {})
        files[labels[sub]] = files.get(labels[sub], 0) + int(n)
        n_subcats[cat] = n_subcats.get(cat, 0) + 1
    rows = [
        {
            **describe(cat, files, n_subcats[cat]),
            "megascenes_id": ids.get(cat, ""),
            "images": int(images[cat]),
            "license_ok_share": round(float(licensed.get(cat, 0.0)), 3),
        }
        for cat, files in scenes.items()
        if n_subcats[cat] >= 2
    ]
    rows.sort(key=lambda r: (-r["opposite_files"], -r["images"], r["category"]))
    _unique_scenes(rows)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_bytes_atomic(out, buf.getvalue().encode())
    log.info(
        "%s MegaScenes scenes with two or more direction subcategories (%s with opposite "
        "sides), of %s photos in the index",
        f"{len(rows):,}",
        f"{sum(r['has_opposite'] for r in rows):,}",
        f"{len(frame):,}",
    )
    return out


def _unique_scenes(rows: list[dict[str, Any]]) -> None:
    """Two categories with one slug get the scene id appended: a list has a scene once."""
    seen: set[str] = set()
    for row in rows:
        if row["scene"] in seen:
            row["scene"] = f"{row['scene']}_{row['megascenes_id']}"
        seen.add(row["scene"])
