"""Parquet and JSON files written atomically: a reader never sees half a file."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pyarrow loads in a fraction of a second: not for the CLI's help
    import pyarrow as pa


def atomic_path(path: Path) -> Path:
    """A temporary sibling of ``path``; rename it over ``path`` when complete."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".tmp-{path.name}-", dir=path.parent)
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


def read_table(path: Path) -> pa.Table:
    import pyarrow.parquet as pq

    return pq.read_table(path)


def write_json(path: Path, data: Any) -> Path:
    text = json.dumps(data, indent=2, sort_keys=True, default=str)
    write_bytes_atomic(path, (text + "\n").encode())
    return path
