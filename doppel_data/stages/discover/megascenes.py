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

READ = ("cat", "subcat", "image_name", "license_short_name")
FILE_BLOCK = 1 << 20  # rows whose file names are encoded together (whole scenes)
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
    return {names[k]: label for k, label in _labelled(names)}


def _labelled(names: list[str]) -> list[tuple[int, str]]:
    """(position, direction) of the names that carry one: a vectorised filter first, the
    rules on what it lets through (a few percent of the names)."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc

    words = "|".join(re.escape(w) for w in direction_words())
    folded = pc.utf8_lower(
        pc.replace_substring_regex(pc.utf8_normalize(pa.array(names), "NFKD"), r"\p{Mn}", "")
    )
    maybe = pc.match_substring_regex(folded, rf"(?:^|[^\p{{L}}\p{{N}}])(?:{words})")
    out = []
    for k in np.flatnonzero(maybe.to_numpy(zero_copy_only=False)).tolist():
        text = names[k].replace("_", " ")
        label = detect(text).label
        if label and not excluded(text):
            out.append((k, label))
    return out


class _Codes:
    """A column as integer codes (-1: null) and its names, built a chunk at a time. Chunks of
    a row group share their dictionary, and a file written from one dictionary repeats it
    in every row group, so each distinct dictionary is kept once and, at the end, their
    concatenation encoded in one pass and each chunk's indices translated. (Arrow's
    ``unify_dictionaries`` took 40 s on an index whose row groups each hold most
    subcategories; pandas' 1.7 s and a frame of the whole index.)"""

    def __init__(self) -> None:
        self.distinct: list[Any] = []  # dictionaries
        self.chunks: list[tuple[int, Any]] = []  # (its dictionary, its indices, -1: null)

    def add(self, column: Any) -> None:
        import numpy as np
        import pyarrow as pa
        import pyarrow.compute as pc

        for chunk in column.chunks:
            if not pa.types.is_dictionary(chunk.type):  # plain strings: a dictionary of its own
                chunk = pc.dictionary_encode(chunk)
            d = chunk.dictionary
            k = next((k for k, seen in enumerate(self.distinct) if seen.equals(d)), None)
            if k is None:
                k = len(self.distinct)
                self.distinct.append(d)
            local = pc.fill_null(chunk.indices, -1).to_numpy(zero_copy_only=False)
            self.chunks.append((k, local.astype(np.int32)))

    def result(self) -> tuple[Any, list[Any]]:
        import numpy as np
        import pyarrow as pa
        import pyarrow.compute as pc

        names = pa.concat_arrays(self.distinct) if self.distinct else pa.array([], pa.string())
        merged = pc.dictionary_encode(names)
        starts = np.cumsum([0, *(len(d) for d in self.distinct)])
        translate = pc.fill_null(merged.indices, -1).to_numpy(zero_copy_only=False)
        out = np.empty(sum(len(c) for _, c in self.chunks), np.int64)
        at = 0
        for k, local in self.chunks:
            table = np.append(translate[starts[k] : starts[k + 1]], -1)  # null (-1) stays -1
            out[at : at + len(local)] = table[local]
            at += len(local)
        return out, merged.dictionary.to_pylist()


def _read_index(index: Path, coded: list[str]) -> tuple[dict[str, tuple[Any, list[Any]]], Any]:
    """Codes and names of the ``coded`` columns, and each row's file
    (:func:`_file_codes`), read a row group at a time, as many at once as there are cores
    (a row group's dictionary pages decode in one thread: 0.9 s for 1.5M subcategories):
    what stays is integer codes and the names' keys, never the whole index at once (2.1 GB
    of peak at 8.8M rows)."""
    from concurrent.futures import ThreadPoolExecutor

    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    from doppel_data.executors import usable_cores

    columns = [*coded, "image_name"]

    def read(k: int) -> Any:
        with pq.ParquetFile(index, read_dictionary=coded) as parquet:
            return parquet.read_row_group(k, columns=columns, use_threads=False)

    codes = {c: _Codes() for c in coded}
    keys = []
    with pq.ParquetFile(index) as parquet:
        groups = parquet.metadata.num_row_groups
    workers = usable_cores()
    with ThreadPoolExecutor(workers) as pool:
        for start in range(0, groups, workers):  # a window of row groups in memory at once
            for group in pool.map(read, range(start, min(start + workers, groups))):
                for c in coded:
                    codes[c].add(group[c])
                names = group["image_name"]
                del group
                if not pc.all(pc.string_is_ascii(names)).as_py():  # ASCII is its own NFC
                    names = pc.utf8_normalize(names, "NFC")
                keys += pc.replace_substring(names, " ", "_").chunks
                del names
    out = {c: codes[c].result() for c in coded}
    return out, _file_codes(keys, out["cat"][0])


def _file_codes(keys: list[Any], cat: Any) -> Any:
    """Each row's file as an integer code of its name key (``bucket.layout.name_key``:
    spaces to underscores, NFC), in arrow, never a Python string a row. Codes tell files
    apart within a scene (``cat``: each row's scene code), all that is asked of them: the
    copies of a file filed under several of a scene's subcategories share one code (a null
    name is one more). Rows are taken scene by scene in blocks of about ``FILE_BLOCK``,
    each block encoded alone: one dictionary over 8.8M names took 4.2 s and 1 GB of peak,
    its hash table far larger than a cache."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc

    names = pa.concat_arrays(keys) if keys else pa.array([], pa.string())
    keys.clear()
    order = np.argsort(cat, kind="stable")
    by_scene = cat[order]
    out = np.empty(len(cat), np.int64)
    start, offset = 0, 1  # 0: a null name
    while start < len(order):
        end = min(start + FILE_BLOCK, len(order))
        if end < len(order):  # a scene stays in one block
            end = int(np.searchsorted(by_scene, by_scene[end - 1], side="right"))
        rows = order[start:end]
        encoded = pc.dictionary_encode(names.take(pa.array(rows)))
        local = pc.fill_null(encoded.indices, -1).to_numpy(zero_copy_only=False)
        out[rows] = np.where(local < 0, 0, local.astype(np.int64) + offset)
        offset += len(encoded.dictionary)
        start = end
    return out


def _distinct(*columns: tuple[Any, int]) -> Any:
    """The distinct rows of integer columns (each with its number of values), as one int64
    key per row, sorted: ``key // size`` recovers the columns before the last."""
    import numpy as np

    key = np.zeros(len(columns[0][0]), np.int64)
    for values, size in columns:
        key = key * size + values
    return np.unique(key)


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
    cat: Any, cats: list[str], sub: Any, subs: list[str], file: Any, ids: dict[str, int]
) -> list[dict[str, Any]]:
    """The scenes with two or more direction subcategories, described (and their code). A
    side counts its distinct files: a copy under two subcategories of one side counts once."""
    import numpy as np

    text = [str(n) for n in subs]
    hits = _labelled(text)
    names = sorted({label for _, label in hits})
    label_of = np.full(len(subs) + 1, -1, np.int64)  # the last: a row without a subcategory
    for k, label in hits:
        label_of[k] = names.index(label)
    row_label = label_of[np.where(sub < 0, len(subs), sub)]
    keep = row_label >= 0
    rows = np.flatnonzero(keep)  # the main category is no side
    of_rows = zip(sub[rows].tolist(), cat[rows].tolist(), strict=True)
    keep[rows] = [text[s] != cats[c] for s, c in of_rows]
    files: dict[int, dict[str, int]] = {}
    n_files = int(file.max(initial=0)) + 1
    sides = _distinct((cat[keep], len(cats)), (row_label[keep], len(names)), (file[keep], n_files))
    pairs, counts = np.unique(sides // n_files, return_counts=True)  # distinct files a side
    for key, n in zip(pairs.tolist(), counts.tolist(), strict=True):
        c, lab = divmod(key, len(names))
        files.setdefault(c, {})[names[lab]] = n
    n_subcats: dict[int, int] = {}
    for c in (_distinct((cat[keep], len(cats)), (sub[keep], len(subs))) // len(subs)).tolist():
        n_subcats[c] = n_subcats.get(c, 0) + 1
    return [
        {**describe(cats[c], f, n_subcats[c]), "megascenes_id": ids.get(cats[c], ""), "code": c}
        for c, f in files.items()
        if n_subcats[c] >= 2
    ]


def run(config: DiscoverConfig, out: Path) -> Path:
    """Write the candidates CSV; returns its path."""
    import numpy as np

    root = open_bucket(config)
    ids = metadata.read_categories(root.cached(layout.CATEGORIES))
    index = root.cached(layout.INDEX)
    metadata.check_index(index, READ)
    columns, file = _read_index(index, [c for c in READ if c != "image_name"])
    (cat, cats), (sub, subs) = columns["cat"], columns["subcat"]
    lic, lics = columns["license_short_name"]
    n_rows = len(cat)
    named = cat >= 0  # a row without a scene name counts nowhere
    cat, sub, lic, file = cat[named], sub[named], lic[named], file[named]
    rows = _scenes(cat, cats, sub, subs, file, ids)
    # a scene's photos are its files, not their copies: each counted once, with its license
    first = np.unique(cat * (int(file.max(initial=0)) + 1) + file, return_index=True)[1]
    del file
    images = np.bincount(cat[first], minlength=len(cats))
    licensed = _licensed(cat[first], lic[first], lics, len(cats))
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
        f"{n_rows:,}",
    )
    return out


def _unique_scenes(rows: list[dict[str, Any]]) -> None:
    """Two categories with one slug get the scene id appended: a list has a scene once."""
    seen: set[str] = set()
    for row in rows:
        if row["scene"] in seen:
            row["scene"] = f"{row['scene']}_{row['megascenes_id']}"
        seen.add(row["scene"])
