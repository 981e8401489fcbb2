"""``export --format hf``: a folder that ``datasets.load_dataset(folder)`` reads, and a hub
repository as it stands (``huggingface-cli upload``, docs/publish.md).

``data/<set>-NNNNN-of-NNNNN.parquet``: every manifest column plus ``img_a`` and ``img_b``,
the two photos embedded as ``datasets`` Image features (``{bytes, path}``), at most
``--shard-mb`` of images a shard, one row group per batch so that a reader streams them.
``README.md``: the dataset card, its YAML header declaring the configs (one split per set),
license, task category and size category.
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from doppel_data.errors import UsageError
from doppel_data.progress import progress_bar
from doppel_data.publish.manifest import image_name
from doppel_data.scene import schemas
from doppel_data.stages.export import credits
from doppel_data.stages.export.common import Exported, rows_of
from doppel_data.stages.export.config import ExportConfig

log = logging.getLogger(__name__)

IMAGE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
SCHEMA = pa.schema([*schemas.MANIFEST, ("img_a", IMAGE), ("img_b", IMAGE)])
BATCH_ROWS, BATCH_BYTES = 64, 16 << 20


def _features() -> dict[str, Any]:
    """The ``datasets`` features of :data:`SCHEMA`, as its parquet metadata declares them."""
    out: dict[str, Any] = {
        f.name: {"dtype": str(f.type), "_type": "Value"} for f in schemas.MANIFEST
    }
    out.update({"img_a": {"_type": "Image"}, "img_b": {"_type": "Image"}})
    return out


def _metadata() -> dict[bytes, bytes]:
    return {b"huggingface": json.dumps({"info": {"features": _features()}}).encode()}


def _read(src: str, folder: str) -> bytes:
    try:
        return Path(src).read_bytes()
    except OSError as e:
        raise UsageError(
            f"{src}: image missing while packing {folder} ({e.strerror}); "
            "crawl or mine its scene again, then split"
        ) from None


def _batches(
    df: pd.DataFrame, folder: str, limit: int, paths: tuple[list[str], list[str]]
) -> Iterator[tuple[pa.RecordBatch, int]]:
    """Record batches of ``df`` with the images read in, each with at most ``limit`` bytes
    of images (unless one row alone has more), and those bytes; ``paths``: each row's two
    Image paths, as credited."""
    limit = min(limit, BATCH_BYTES)
    rows: list[dict[str, Any]] = []
    size = 0
    columns = df[list(schemas.MANIFEST.names)]
    records = columns.astype(object).where(columns.notna(), None).to_dict("records")
    sources = ((abs_a, abs_b) for _, _, abs_a, _, _, abs_b in rows_of(df))
    for record, (abs_a, abs_b), path_a, path_b in zip(records, sources, *paths, strict=True):
        # a new dict: ``records`` must not keep every image of the set alive until the end
        data_a, data_b = _read(abs_a, folder), _read(abs_b, folder)
        row = {
            **record,
            "img_a": {"bytes": data_a, "path": path_a},
            "img_b": {"bytes": data_b, "path": path_b},
        }
        n = len(data_a) + len(data_b)
        if rows and (len(rows) >= BATCH_ROWS or size + n > limit):
            yield pa.RecordBatch.from_pylist(rows, schema=SCHEMA), size
            rows, size = [], 0
        rows.append(row)
        size += n
    if rows:
        yield pa.RecordBatch.from_pylist(rows, schema=SCHEMA), size


def _write_set(
    df: pd.DataFrame, name: str, data: Path, limit: int, paths: tuple[list[str], list[str]]
) -> int:
    """The shards of one set; returns how many."""
    schema = SCHEMA.with_metadata(_metadata())
    shards: list[Path] = []
    writer: pq.ParquetWriter | None = None
    in_shard = 0
    with progress_bar(f"packing {name}", total=len(df)) as advance:
        for batch, size in _batches(df, name, limit, paths):
            if writer is None or (in_shard and in_shard + size > limit):
                if writer is not None:
                    writer.close()
                shards.append(data / f"{name}-{len(shards):05d}.parquet")
                writer, in_shard = pq.ParquetWriter(shards[-1], schema), 0
            writer.write_batch(batch)
            in_shard += size
            advance(batch.num_rows)
    if writer is not None:
        writer.close()
    for i, path in enumerate(shards):
        path.rename(data / f"{name}-{i:05d}-of-{len(shards):05d}.parquet")
    return len(shards)


def write(config: ExportConfig, manifests: dict[str, pd.DataFrame], out: Path) -> Exported:
    """The shards of every non-empty set and their dataset card."""
    if config.copy or config.matches:
        raise UsageError("--format hf embeds the images: --copy and --matches do not apply")
    catalog, done = credits.Catalog(config.manifest_dir / "data"), Exported()
    data = out / "data"
    data.mkdir(parents=True)
    shards = {}
    for name, df in manifests.items():
        files = ([], [])  # type: tuple[list[str], list[str]]
        for side, (rel_col, id_col) in enumerate((("path_a", "image_a"), ("path_b", "image_b"))):
            for rel, image_id in zip(df[rel_col], df[id_col], strict=True):
                path = f"{name}/{image_name(rel, image_id)}"
                files[side].append(path)
                done.credit(catalog, path, rel, image_id)
        done.files[name] = files
        if len(df):
            shards[name] = _write_set(df, name, data, config.shard_mb << 20, files)
            log.info("%s: %s pairs in %d shards", name, f"{len(df):,}", shards[name])
    write_card(out, manifests, shards, done)
    return done


def _license_ids(credited: dict[str, dict[str, object]]) -> list[str]:
    """Hub license ids of the photos' licenses (``cc-by-sa-4.0``), ``other`` for the rest."""
    out = set()
    for row in credited.values():
        name = str(row["license"] or "").lower()
        m = re.fullmatch(r"cc[ -](by(?:-nc)?(?:-sa|-nd)?)[ -](\d\.\d)(?: \w+)?", name)
        out.add(f"cc-{m[1]}-{m[2]}" if m else "cc0-1.0" if name.startswith("cc0") else "other")
    return sorted(out)


def _size_category(n: int) -> str:
    for limit, name in (
        (1_000, "n<1K"),
        (10_000, "1K<n<10K"),
        (100_000, "10K<n<100K"),
        (1_000_000, "100K<n<1M"),
        (10_000_000, "1M<n<10M"),
    ):
        if n < limit:
            return name
    return "10M<n<100M"


def _yaml(
    manifests: dict[str, pd.DataFrame], shards: dict[str, int], ids: list[str], data: Path
) -> str:
    features = [(f.name, str(f.type)) for f in schemas.MANIFEST] + [
        ("img_a", "image"),
        ("img_b", "image"),
    ]
    lines = ["---", "license:", *[f"- {i}" for i in ids]]
    if "other" in ids:
        lines += ["license_name: per-image (see CREDITS.md)", "license_link: CREDITS.md"]
    lines += [
        "task_categories:",
        "- image-classification",
        "tags:",
        "- doppelgangers",
        "- structure-from-motion",
        "- image-pairs",
        "size_categories:",
        f"- {_size_category(sum(len(m) for m in manifests.values()))}",
        "pretty_name: Doppelgangers-style image pairs",
        "configs:",
        "- config_name: default",
        "  data_files:",
    ]
    for name in shards:
        lines += [f"  - split: {name}", f"    path: data/{name}-*.parquet"]
    lines += ["dataset_info:", "  features:"]
    lines += [f"  - name: {n}\n    dtype: {t}" for n, t in features]
    # each split's name, rows and bytes: datasets warns that the field is malformed without all
    # three
    sizes = {n: sum(p.stat().st_size for p in data.glob(f"{n}-*.parquet")) for n in shards}
    lines += ["  splits:"]
    lines += [
        f"  - name: {n}\n    num_examples: {len(manifests[n])}\n    num_bytes: {sizes[n]}"
        for n in shards
    ]
    total = sum(sizes.values())
    lines += [f"  download_size: {total}", f"  dataset_size: {total}"]
    return "\n".join([*lines, "---"])


def write_card(
    out: Path, manifests: dict[str, pd.DataFrame], shards: dict[str, int], done: Exported
) -> None:
    ids = _license_ids(done.credited)
    body = [
        "",
        "# Doppelgangers-style image pairs",
        "",
        "Pairs of photos of a landmark: label 1 when both show the same side, 0 when they show",
        "different but similar sides (doppelgangers, Cai et al., ICCV 2023). Made by",
        "doppel-data. Each row holds both photos (`img_a`, `img_b`) and the manifest's columns.",
        "",
        "| split | pairs |",
        "|---|---|",
        *[f"| {n} | {len(manifests[n]):,} |" for n in manifests],
        "",
        "Every photo keeps its author and license: `credits.csv` (one row per photo,",
        "`path` is the Image feature's `path`) and `CREDITS.md`. Share them with the data.",
        "",
        "```python",
        "from datasets import load_dataset",
        'ds = load_dataset("path/or/hub-id", split="test")',
        "```",
    ]
    text = _yaml(manifests, shards, ids, out / "data") + "\n" + "\n".join(body) + "\n"
    (out / "README.md").write_text(text)
