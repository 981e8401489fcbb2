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

import logging
import re
from pathlib import Path
from typing import Any

from doppel_data.bucket import layout, metadata
from doppel_data.bucket.roots import open_bucket
from doppel_data.labels.directions import detect, direction_words, opposite
from doppel_data.labels.subjects import excluded
from doppel_data.publish.licenses import DEFAULT_LICENSES, allowed_families, license_family
from doppel_data.scene.files import write_csv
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


def _codes(frame: Any, column: str) -> tuple[Any, list[Any]]:
    """A categorical column as integer codes (-1: null) and its categories. pandas unifies
    the chunks' dictionaries faster than arrow's ``unify_dictionaries`` (3 s against 40 on
    an index whose row groups each hold most subcategories)."""
    import numpy as np

    values = frame[column]
    return values.cat.codes.to_numpy().astype(np.int64), values.cat.categories.tolist()


def _licensed(cat: Any, lic: Any, names: list[Any], n_cats: int) -> Any:
    """Per scene code: the share of its photos whose license the default rule allows."""
    import numpy as np

    allowed = allowed_families(DEFAULT_LICENSES)
    ok = np.array([license_family(n) in allowed for n in names] + [False], bool)
    lic = np.where(lic < 0, len(names), lic)  # a null license: not allowed
    good = np.bincount(cat, weights=ok[lic], minlength=n_cats)
    return good / np.maximum(np.bincount(cat, minlength=n_cats), 1)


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


def _scenes(
    cat: Any, cats: list[str], sub: Any, subs: list[str], ids: dict[str, int]
) -> list[dict[str, Any]]:
    """The scenes with two or more direction subcategories, described (and their code)."""
    import numpy as np

    labels = subcategory_labels([str(n) for n in subs])
    labelled = np.array([str(n) in labels for n in subs] + [False], bool)
    keep = labelled[np.where(sub < 0, len(subs), sub)]
    pairs, counts = np.unique(cat[keep] * len(subs) + sub[keep], return_counts=True)
    files: dict[int, dict[str, int]] = {}
    n_subcats: dict[int, int] = {}
    for key, n in zip(pairs.tolist(), counts.tolist(), strict=True):
        c, s = divmod(key, len(subs))
        if subs[s] == cats[c]:
            continue  # the main category is not a side
        label = labels[str(subs[s])]
        files.setdefault(c, {})[label] = files.get(c, {}).get(label, 0) + n
        n_subcats[c] = n_subcats.get(c, 0) + 1
    return [
        {**describe(cats[c], f, n_subcats[c]), "megascenes_id": ids.get(cats[c], ""), "code": c}
        for c, f in files.items()
        if n_subcats[c] >= 2
    ]


def run(config: DiscoverConfig, out: Path) -> Path:
    """Write the candidates CSV; returns its path."""
    import numpy as np
    import pyarrow.parquet as pq

    root = open_bucket(config)
    ids = metadata.read_categories(root.cached(layout.CATEGORIES))
    index = root.cached(layout.INDEX)
    metadata.check_index(index, READ)
    table = pq.read_table(index, columns=list(READ), read_dictionary=list(READ))
    frame = table.to_pandas()
    cat, cats = _codes(frame, "cat")
    sub, subs = _codes(frame, "subcat")
    lic, lics = _codes(frame, "license_short_name")
    del frame
    named = cat >= 0  # a row without a scene name counts nowhere
    cat, sub, lic = cat[named], sub[named], lic[named]
    rows = _scenes(cat, cats, sub, subs, ids)
    images = np.bincount(cat, minlength=len(cats))
    licensed = _licensed(cat, lic, lics, len(cats))
    for row in rows:
        k = row.pop("code")
        row.update(images=int(images[k]), license_ok_share=round(float(licensed[k]), 3))
    rows.sort(key=lambda r: (-r["opposite_files"], -r["images"], r["category"]))
    _unique_scenes(rows)
    write_csv(out, rows, COLUMNS)
    log.info(
        "%s MegaScenes scenes with two or more direction subcategories (%s with opposite "
        "sides), of %s photos in the index",
        f"{len(rows):,}",
        f"{sum(r['has_opposite'] for r in rows):,}",
        f"{table.num_rows:,}",
    )
    return out


def _unique_scenes(rows: list[dict[str, Any]]) -> None:
    """Two categories with one slug get the scene id appended: a list has a scene once."""
    seen: set[str] = set()
    for row in rows:
        if row["scene"] in seen:
            row["scene"] = f"{row['scene']}_{row['megascenes_id']}"
        seen.add(row["scene"])
