"""A scene's pairs as split reads them, samples them and writes them, in arrow.

A split reads hundreds of scenes: each is a few arrow operations on its own columns (no pandas
frame per scene, no Python object per pair except the pair id's hash), and the manifest rows
of a set are concatenated once.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from doppel_data.errors import UsageError
from doppel_data.sampling import PAIR_KEY, sample_table
from doppel_data.scene import schemas
from doppel_data.scene.files import read_checked
from doppel_data.scene.folder import FLIP_SUFFIX, IMAGES_HINT, Scene, flip_id

# what a set keeps of a pairs file (the rest: the manifest's own columns, and the images')
PAIR_COLUMNS = [
    "scene",
    "image_a",
    "image_b",
    "label",
    "verified",
    "n_raw_matches",
    "n_inliers",
    "n_kp_a",
    "n_kp_b",
]
IMAGE_COLUMNS = ["image_id", "local_path", "sha1"]


def _plain(table: pa.Table) -> pa.Table:
    """String columns as plain strings (a file may hold large or dictionary strings), so the
    string kernels below see one type."""
    fields = [
        pa.field(f.name, pa.string())
        if pa.types.is_large_string(f.type) or pa.types.is_dictionary(f.type)
        else f
        for f in table.schema
    ]
    schema = pa.schema(fields)
    return table if schema.equals(table.schema) else table.cast(schema)


def _is_in(values: pa.ChunkedArray, ids: set[str]) -> pa.ChunkedArray:
    return pc.is_in(values, value_set=pa.array(sorted(ids), pa.string()))


def candidates(
    scene: Scene, path: Path, *, unverified: bool, flagged: set[str], refused: set[str]
) -> tuple[pa.Table, int]:
    """The pairs of a pairs file a set may take: labelled, verified (unless ``unverified``),
    touching no image of ``flagged`` (the mislabel filter's) nor of ``refused`` (by its
    license); a mirror counts as its original. In :data:`PAIR_KEY` order, as samples draw
    them. And how many pairs it left out only for touching a flagged image."""
    hint = f"run doppel-data {'flip' if path == scene.flip_pairs else 'mine-pairs'} {scene.root}"
    table = read_checked(
        path,
        schemas.PAIRS,
        hint=hint,
        columns=PAIR_COLUMNS,
        optional=("source", "flipped"),
        arrow=True,
    )
    table = _plain(table)
    ok = pc.is_valid(table["label"])
    if not unverified:
        ok = pc.and_(ok, pc.fill_null(table["verified"], False))
    if refused:
        ok = pc.and_(ok, pc.invert(_touches(table, refused)))
    lost = 0
    if flagged:
        touch = _touches(table, flagged)
        lost = pc.sum(pc.and_(ok, touch)).as_py() or 0
        ok = pc.and_(ok, pc.invert(touch))
    table = table.filter(ok)
    return table.take(pc.sort_indices(table, [(c, "ascending") for c in PAIR_KEY])), lost


def _touches(table: pa.Table, ids: set[str]) -> pa.ChunkedArray:
    """Pairs with an image of ``ids`` on either side (a mirror counts as its original)."""
    bad = ids | {flip_id(i) for i in ids}
    return pc.or_(_is_in(table["image_a"], bad), _is_in(table["image_b"], bad))


def balanced(
    table: pa.Table, cap: int | None, rng: np.random.Generator, strict: bool, presorted: bool
) -> pa.Table:
    """Half positives, half negatives up to ``cap``; ``strict`` drops the excess of the larger
    side (test), otherwise the larger side fills what the smaller can't (training).
    ``presorted``: ``table`` is in :data:`PAIR_KEY` order already (:func:`candidates`)."""
    pos = table.filter(pc.equal(table["label"], 1))
    neg = table.filter(pc.equal(table["label"], 0))
    cap = cap if cap is not None else len(table)
    if strict:
        n_pos = n_neg = min(len(pos), len(neg), cap // 2)
    else:
        n_neg = min(len(neg), cap // 2)
        n_pos = min(len(pos), cap - n_neg)
        n_neg = min(len(neg), cap - n_pos)
    take = [sample_table(t, n, rng, presorted=presorted) for t, n in ((pos, n_pos), (neg, n_neg))]
    return pa.concat_tables(take)


def has_negatives(table: pa.Table) -> bool:
    return bool(pc.any(pc.equal(table["label"], 0)).as_py())


def source_ids(ids: pa.ChunkedArray) -> pa.ChunkedArray:
    """The image each mirrored copy was made from (:func:`doppel_data.scene.folder.source_id`)."""
    mirror = pc.ends_with(ids, FLIP_SUFFIX)
    if not pc.any(mirror).as_py():
        return ids
    return pc.if_else(mirror, pc.utf8_slice_codeunits(ids, 0, -len(FLIP_SUFFIX)), ids)


def flip_sources(flips: pa.Table, natural: pa.Table) -> pa.Table:
    """The positives the mirrored pairs were made from."""
    keys = pc.binary_join_element_wise(
        source_ids(flips["image_a"]), source_ids(flips["image_b"]), "\x1f"
    )
    have = pc.binary_join_element_wise(natural["image_a"], natural["image_b"], "\x1f")
    return natural.filter(pc.is_in(have, value_set=pc.unique(keys)))


def read_images(scene: Scene) -> pa.Table:
    """Where each image of a pair lies and its sha1, mirrors after the originals (``mirror``),
    with the originals' status, license and artist for the license rule, and the size and
    dHash of the file its writer kept (``local_bytes``, ``dhash``, where it did)."""
    hint = f"{IMAGES_HINT} {scene.root}"
    tables = [
        read_checked(
            scene.images,
            schemas.IMAGES_READ,
            hint=hint,
            columns=[*IMAGE_COLUMNS, "status"],
            optional=("license", "artist", "local_bytes", "dhash"),
            arrow=True,
        )
    ]
    if scene.flip_images.is_file():
        tables.append(
            read_checked(
                scene.flip_images,
                schemas.IMAGES_READ,
                hint=f"run doppel-data flip {scene.root}",
                columns=IMAGE_COLUMNS,
                optional=("local_bytes", "dhash"),
                arrow=True,
            )
        )
    tables = [
        _plain(t).append_column("mirror", pa.repeat(k > 0, len(t))) for k, t in enumerate(tables)
    ]
    return pa.concat_tables(tables, promote_options="permissive")


def manifest_rows(
    table: pa.Table, images: pa.Table, where: tuple[Scene, str], set_name: str, split: str
) -> pa.Table:
    """A set's rows for a scene's sampled pairs, by scene and pair id: image paths under the
    dataset ``root`` (``where``: the scene and its root's name), sha1s, source, pair id."""
    scene, root = where
    n, names = len(table), table.column_names
    source = pc.fill_null(
        table["source"] if "source" in names else pa.nulls(n, pa.string()), "natural"
    )
    ids = pair_ids(table["scene"], table["image_a"], table["image_b"], source)
    if pc.count_distinct(table["scene"]).as_py() <= 1:  # a scene's rows: by pair id alone
        order = pc.sort_indices(ids)
    else:
        order = pc.sort_indices(
            pa.table({"scene": table["scene"], "pair_id": ids}),
            [("scene", "ascending"), ("pair_id", "ascending")],
        )
    wanted = [*PAIR_COLUMNS, *(["flipped"] if "flipped" in names else [])]
    table = table.select(wanted).take(order)  # the columns the rows keep, not every one
    cols = {name: table[name] for name in PAIR_COLUMNS}
    cols["pair_id"], cols["source"] = ids.take(order), source.take(order)
    for side in ("a", "b"):
        ids = table[f"image_{side}"]
        at = pc.index_in(ids, value_set=images["image_id"])
        if at.null_count:
            missing = ids.filter(pc.is_null(at))[0].as_py()
            raise UsageError(
                f"{scene.root}: image {missing} of a pair is not in "
                "images.parquet; mine the scene again"
            )
        local = images["local_path"].take(at)
        cols[f"path_{side}"] = pc.binary_join_element_wise(f"{root}/{scene.name}/", local, "")
        cols[f"sha1_{side}"] = images["sha1"].take(at)
    cols["flipped"] = table["flipped"] if "flipped" in names else pa.nulls(n, pa.string())
    cols["set"], cols["split"] = pa.repeat(set_name, n), pa.repeat(split, n)
    return pa.table({f.name: cols[f.name] for f in schemas.MANIFEST}).cast(schemas.MANIFEST)


def in_order(rows: pa.Table) -> pa.Table:
    """Manifest rows by scene and pair id, as the manifests hold them."""
    rows = rows.cast(schemas.MANIFEST)
    return rows.take(pc.sort_indices(rows, [("scene", "ascending"), ("pair_id", "ascending")]))


def pair_ids(*columns: pa.ChunkedArray) -> pa.Array:
    """sha1 of ``scene|image_a|image_b|source``, 16 hex digits: stable across runs."""
    keys = pc.binary_join_element_wise(*columns, "|").cast(pa.binary()).to_pylist()
    sha1 = hashlib.sha1
    # the first 8 bytes of each digest, in hex, as one string buffer of 16-byte values:
    # half the time of a hexdigest a row, which holds the GIL the scene threads share
    digits = b"".join([sha1(k).digest()[:8] for k in keys]).hex().encode()
    offsets = np.arange(0, 16 * (len(keys) + 1), 16, dtype=np.int32)
    return pa.Array.from_buffers(
        pa.string(), len(keys), [None, pa.py_buffer(offsets), pa.py_buffer(digits)]
    )
