"""``validate --export OUT``: the checksums of an export and the coverage of its credits."""

from __future__ import annotations

import csv
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from doppel_data.errors import UsageError
from doppel_data.publish.manifest import SETS
from doppel_data.scene import checksums, markers, paths

MAX_LISTED = 20


def _credited(out: Path) -> tuple[set[str], list[str]]:
    path = out / "credits.csv"
    if not path.is_file():
        return set(), ["credits.csv: missing"]
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return {r["path"] for r in rows}, []


def _exported_files(out: Path) -> tuple[set[str], list[str]]:
    """The image files the export's rows name (``manifest/<set>.parquet``)."""
    files: set[str] = set()
    found = []
    for s in SETS:
        path = out / "manifest" / f"{s}.parquet"
        try:
            table = pq.read_table(path, columns=["file_a", "file_b"])
        except (OSError, pa.ArrowException) as e:
            found.append(f"manifest/{s}.parquet: not readable ({e})")
            continue
        for column in ("file_a", "file_b"):
            files.update(table.column(column).to_pylist())
    return files, found


def problems(folder: Path) -> list[str]:
    """Every problem of the export in ``folder``, one line each."""
    out = folder
    marker = markers.read(out, "export")
    if marker is None:
        return [f"{out}: no finished export here (no export marker)"]
    found = checksums.problems(out)
    credited, found_c = _credited(out)
    files, found_f = _exported_files(out)
    found += found_c + found_f
    # hf embeds the photos in its shards; an ids release names them for hydrate
    embedded = marker.get("summary", {}).get("format") in ("hf", "ids")
    found += [
        f"{f}: an exported image with no row in credits.csv" for f in sorted(files - credited)
    ]
    for f in sorted(credited):
        try:  # an export is someone else's folder: nothing outside it is looked at
            path = paths.inside(out, f, where="credits.csv", links=True)
        except UsageError as e:
            found.append(str(e))
            continue
        if not embedded and not path.is_file():
            found.append(f"{f}: in credits.csv but not in the export")
    if len(found) > MAX_LISTED:
        found = [*found[:MAX_LISTED], f"... and {len(found) - MAX_LISTED} more"]
    return found
