"""Parquet and JSON files written atomically: a reader never sees half a file."""

from __future__ import annotations

import csv
import functools
import io
import json
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pyarrow loads in a fraction of a second: not for the CLI's help
    import pandas as pd
    import pyarrow as pa


@functools.cache
def _umask() -> int:
    """The process umask (read without changing it where /proc tells it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_path(path: Path) -> Path:
    """A temporary sibling of ``path``; rename it over ``path`` when complete. It gets the
    mode a plain ``open`` would give (mkstemp's 0600 would hide a dataset from its team)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".tmp-{path.name}-", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
    finally:
        os.close(fd)
    return Path(tmp)


def write_bytes_atomic(path: Path, data: bytes, *, fsync: bool = True) -> None:
    """``fsync=False`` where a reader verifies the file anyway (downloads are decoded on
    resume): a killed process loses nothing the kernel already has."""
    tmp = atomic_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_table(table: pa.Table, path: Path) -> Path:
    """Write a parquet file atomically, with settings that make equal tables equal bytes."""
    import pyarrow.parquet as pq

    tmp = atomic_path(path)
    try:
        pq.write_table(table, tmp, compression="zstd", write_statistics=True)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_frame(frame: pd.DataFrame, schema: pa.Schema, path: Path, *, rows: int = 250_000) -> Path:
    """Write a DataFrame atomically in row groups of ``rows``, converting one group at a time:
    a table of millions of pairs is never held twice (pandas and arrow)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tmp = atomic_path(path)
    try:
        with pq.ParquetWriter(tmp, schema, compression="zstd", write_statistics=True) as writer:
            for start in range(0, max(len(frame), 1), rows):
                part = frame.iloc[start : start + rows]
                writer.write_table(pa.Table.from_pandas(part, schema, preserve_index=False))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def read_table(path: Path) -> pa.Table:
    import pyarrow.parquet as pq

    return pq.read_table(path)


def read_columns(path: Path, columns: list[str]) -> pd.DataFrame:
    """These columns of a parquet file; one the file lacks (written before it existed) is
    all None."""
    import pyarrow.parquet as pq

    names = pq.read_schema(path).names
    frame = pq.read_table(path, columns=[c for c in columns if c in names]).to_pandas()
    for c in columns:
        if c not in frame:
            frame[c] = None
    return frame[columns]


def write_json(path: Path, data: Any) -> Path:
    text = json.dumps(data, indent=2, sort_keys=True, default=str)
    write_bytes_atomic(path, (text + "\n").encode())
    return path


def _family(t: pa.DataType) -> str:
    import pyarrow as pa

    for name, test in (
        ("integer", pa.types.is_integer),
        ("float", pa.types.is_floating),
        ("bool", pa.types.is_boolean),
        ("list", pa.types.is_list),
        ("null", pa.types.is_null),
    ):
        if test(t):
            return name
    if pa.types.is_string(t) or pa.types.is_large_string(t) or pa.types.is_dictionary(t):
        return "string"
    return str(t)


def compatible(have: pa.DataType, want: pa.DataType) -> bool:
    """Readable as ``want`` once in pandas (int8 as int64, a string as a large string)."""
    h, w = _family(have), _family(want)
    return h == w or h == "null" or (h == "integer" and w == "float")


def read_checked(
    path: Path,
    schema: pa.Schema | None = None,
    *,
    hint: str,
    columns: list[str] | None = None,
    optional: tuple[str, ...] = (),
    arrow: bool = False,
) -> Any:
    """A parquet file as a DataFrame, refused in one line (naming the file and what writes
    it: ``hint``) when it is missing, truncated, not parquet, or lacks ``schema``'s columns.
    ``optional``: more columns, read where the file has them (written before they existed).
    With ``arrow`` the arrow table itself (ten million ids as arrow strings, not as ten
    million Python objects)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from doppel_data.errors import UsageError

    if not path.is_file():
        raise UsageError(f"{path}: no such file; {hint}")
    wanted = columns
    try:
        with pq.ParquetFile(path) as file:  # one open for the schema and the columns
            if columns is not None:  # only columns the file has: a missing one is named below
                names = file.schema_arrow.names
                columns = [c for c in columns + list(optional) if c in names]
            table = file.read(columns=columns)
    except (pa.ArrowException, OSError, ValueError) as e:
        raise UsageError(f"{path}: not a readable parquet file ({e}); {hint}") from None
    for f in schema or []:
        if wanted is not None and f.name not in wanted:
            continue
        if f.name not in table.schema.names:
            raise UsageError(f"{path}: no column {f.name}; {hint}")
        have = table.schema.field(f.name).type
        if not compatible(have, f.type):
            raise UsageError(f"{path}: column {f.name} holds {have}, not {f.type}; {hint}")
    if wanted is not None and (absent := [c for c in wanted if c not in table.schema.names]):
        raise UsageError(f"{path}: no column {absent[0]}; {hint}")
    return table if arrow else table.to_pandas()


def write_csv(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> Path:
    """Rows as CSV (columns in this order, missing values empty, extra keys left out)."""
    buf = io.StringIO()
    writer = csv.DictWriter(
        buf, fieldnames=columns, lineterminator="\n", restval="", extrasaction="ignore"
    )
    writer.writeheader()
    writer.writerows(rows)
    write_bytes_atomic(path, buf.getvalue().encode())
    return path
