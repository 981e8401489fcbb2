"""The one reader of COLMAP's database, and the settings stamp it carries.

COLMAP's database is documented SQLite: counts need no blobs, and the blobs are plain arrays
(keypoints float32 rows x cols, SIFT descriptors uint8 rows x 128, matches uint32 rows x 2).
Image ids follow extraction order, so everything leaves here keyed by image *name*. Pairs are
keyed by COLMAP's pair id (:func:`pair_id`), the one place its formula is written.

The stamp is a table of our own, ``doppel_settings``, in the same file: the settings that
filled the database (see :mod:`doppel_data.colmap.options`). COLMAP ignores it.
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

MAX_IMAGES = 2147483647  # COLMAP: pair_id = MAX_IMAGES * smaller image id + larger image id
STAMP_TABLE = "doppel_settings"


def pair_id(image_id1: int, image_id2: int) -> int:
    a, b = sorted((image_id1, image_id2))
    return MAX_IMAGES * a + b


def split_pair_ids(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Image ids (smaller, larger) of COLMAP pair ids."""
    return ids // MAX_IMAGES, ids % MAX_IMAGES


class Database:
    """Read-only access to one COLMAP database file (absent: an empty database)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    @contextlib.contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        self._recovered()
        con = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True)
        try:
            yield con
        finally:
            con.close()

    def _recovered(self) -> None:
        """A process killed while writing leaves a hot journal (or a write-ahead log) that
        only a writable connection rolls back or replays (read-only, SQLite answers "attempt
        to write a readonly database"): let one do it, as the next writer would, first."""
        if not any(Path(f"{self.path}{s}").exists() for s in ("-journal", "-wal")):
            return
        try:
            con = sqlite3.connect(self.path, timeout=60)
            try:
                con.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
            finally:
                con.close()
        except sqlite3.Error:
            pass  # a file we may not write (a published database): read it as it is

    def _sql(self, query: str, args: tuple[object, ...] = ()) -> list[tuple[Any, ...]]:
        if not self.path.exists():
            return []
        with self._connect() as con:
            try:
                return con.execute(query, args).fetchall()
            except sqlite3.OperationalError as e:
                if "no such table" in str(e):  # stamped, not filled yet
                    return []
                raise

    def image_ids(self) -> dict[str, int]:
        return {name: iid for iid, name in self._sql("SELECT image_id, name FROM images")}

    def extracted(self) -> set[str]:
        """Images whose features are in the database."""
        return {r[0] for r in self._sql("SELECT name FROM images JOIN keypoints USING (image_id)")}

    def keypoint_counts(self) -> dict[str, int]:
        """Image name -> number of keypoints."""
        return dict(self._sql("SELECT name, rows FROM images JOIN keypoints USING (image_id)"))

    def matched_pair_ids(self) -> np.ndarray:
        """COLMAP pair ids (int64) of the pairs matched already, also those with no match."""
        ids: np.ndarray = self._frame("SELECT pair_id FROM matches", ("pair_id",))[
            "pair_id"
        ].to_numpy()
        return ids

    def _frame(self, query: str, columns: tuple[str, ...], batch: int = 200_000) -> pd.DataFrame:
        """Integer columns of a query, fetched in batches into arrays: no list of millions of
        tuples (the memory of a large scene's pairs is the table itself)."""
        parts: list[list[np.ndarray]] = [[] for _ in columns]
        if self.path.exists():
            with self._connect() as con:
                try:
                    cursor = con.execute(query)
                    while rows := cursor.fetchmany(batch):
                        for k, values in enumerate(zip(*rows, strict=True)):
                            parts[k].append(np.array(values, np.int64))
                except sqlite3.OperationalError as e:
                    if "no such table" not in str(e):  # stamped, not filled yet
                        raise
        return pd.DataFrame(
            {
                c: np.concatenate(p) if p else np.zeros(0, np.int64)
                for c, p in zip(columns, parts, strict=True)
            }
        )

    def pairs(self) -> pd.DataFrame:
        """One row per pair with raw matches: names (sorted), keypoints, raw matches, inliers,
        and the two-view geometry's name. Read in batches into arrays: memory is the table."""
        import pycolmap

        names = {iid: n for n, iid in self.image_ids().items()}
        kp = self._frame("SELECT image_id, rows FROM keypoints", ("image_id", "rows"))
        n_kp = dict(zip(kp["image_id"].tolist(), kp["rows"].tolist(), strict=True))
        raw = self._frame(
            "SELECT pair_id, rows FROM matches WHERE rows > 0", ("pair_id", "n_raw_matches")
        )
        geo = self._frame(
            "SELECT pair_id, rows, config FROM two_view_geometries",
            ("pair_id", "n_inliers", "config"),
        )
        df = raw.merge(geo, on="pair_id", how="left")
        df["n_inliers"] = df["n_inliers"].fillna(0).astype(np.int64)
        configs = {
            c: pycolmap.TwoViewGeometryConfiguration(int(c)).name
            for c in df["config"].dropna().unique()
        }
        df["config"] = df["config"].map(configs).fillna("UNDEFINED")
        ia, ib = split_pair_ids(df["pair_id"].to_numpy(np.int64))
        na, nb = pd.Series(ia).map(names), pd.Series(ib).map(names)
        ka, kb = pd.Series(ia).map(n_kp), pd.Series(ib).map(n_kp)
        swap = (na > nb).to_numpy()
        df["name_a"], df["name_b"] = np.where(swap, nb, na), np.where(swap, na, nb)
        df["n_kp_a"], df["n_kp_b"] = np.where(swap, kb, ka), np.where(swap, ka, kb)
        cols = ["name_a", "name_b", "n_kp_a", "n_kp_b", "n_raw_matches", "n_inliers", "config"]
        return df[cols]

    def descriptors(self, name: str) -> np.ndarray:
        """SIFT descriptors of one image (uint8, rows x 128); empty when none."""
        return next(self.iter_descriptors([name]))

    def iter_descriptors(self, names: list[str]) -> Iterator[np.ndarray]:
        """SIFT descriptors of each name in turn, over one connection: one image in memory."""
        if not self.path.exists():
            yield from (np.zeros((0, 128), np.uint8) for _ in names)
            return
        query = (
            "SELECT d.rows, d.cols, d.data FROM descriptors d JOIN images USING (image_id) "
            "WHERE name = ?"
        )
        with self._connect() as con:
            for name in names:
                row = con.execute(query, (name,)).fetchone()
                if not row or not row[0]:
                    yield np.zeros((0, 128), np.uint8)
                else:
                    yield np.frombuffer(row[2], np.uint8).reshape(row[0], row[1])

    def keypoints(self, image_id: int) -> np.ndarray:
        rows = self._sql("SELECT rows, cols, data FROM keypoints WHERE image_id = ?", (image_id,))
        if not rows or not rows[0][0]:
            return np.zeros((0, 2), np.float32)
        n, cols, blob = rows[0]
        return np.frombuffer(blob, np.float32).reshape(n, cols)

    def features(self, name: str) -> tuple[np.ndarray, np.ndarray] | None:
        """Keypoints (rows x 2, 4 or 6: x, y and COLMAP's affine shape, original pixels) and
        SIFT descriptors (uint8) of one image; None when it was not extracted."""
        ids = self.image_ids()
        if name not in ids:
            return None
        return self.keypoints(ids[name]), self.descriptors(name)

    def inlier_points(self, name_a: str, name_b: str) -> tuple[np.ndarray, np.ndarray] | None:
        """Verified match coordinates (in original pixels) of two images, or None."""
        found = self._pair_matches("two_view_geometries", name_a, name_b)
        if found is None:
            return None
        ia, ib, matches = found
        ka, kb = self.keypoints(ia), self.keypoints(ib)
        return ka[matches[:, 0], :2], kb[matches[:, 1], :2]

    def match_indices(self, name_a: str, name_b: str) -> tuple[np.ndarray, np.ndarray] | None:
        """Every raw match of two images as keypoint index pairs (columns in (a, b) order),
        and whether geometric verification kept it; None when the pair was never matched."""
        found = self._pair_matches("matches", name_a, name_b)
        if found is None:
            return None
        ia, ib, raw = found
        inliers = self._match_rows("two_view_geometries", ia, ib)
        kept = set(map(tuple, inliers.tolist())) if inliers is not None else set()
        return raw.astype(np.int64), np.array([tuple(m) in kept for m in raw.tolist()], bool)

    def match_points(
        self, name_a: str, name_b: str
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Every raw match of two images: coordinates in each (original pixels) and whether
        geometric verification kept it; None when the pair was never matched."""
        found = self.match_indices(name_a, name_b)
        if found is None:
            return None
        raw, verified = found
        ids = self.image_ids()
        ka, kb = self.keypoints(ids[name_a]), self.keypoints(ids[name_b])
        return ka[raw[:, 0], :2], kb[raw[:, 1], :2], verified

    def _pair_matches(
        self, table: str, name_a: str, name_b: str
    ) -> tuple[int, int, np.ndarray] | None:
        """Both image ids and the pair's match rows of a table, or None."""
        ids = self.image_ids()
        if name_a not in ids or name_b not in ids:
            return None
        ia, ib = ids[name_a], ids[name_b]
        rows = self._match_rows(table, ia, ib)
        return None if rows is None else (ia, ib, rows)

    def _match_rows(self, table: str, ia: int, ib: int) -> np.ndarray | None:
        """Match index pairs of a table, columns in (ia, ib) order."""
        rows = self._sql(f"SELECT rows, data FROM {table} WHERE pair_id = ?", (pair_id(ia, ib),))
        if not rows or not rows[0][0]:
            return None
        matches = np.frombuffer(rows[0][1], np.uint32).reshape(-1, 2)
        return matches[:, ::-1] if ia > ib else matches  # COLMAP stores the smaller id first

    def stamp(self) -> dict[str, Any] | None:
        """The settings that filled this database; None for a database we did not stamp."""
        rows = self._sql(f"SELECT value FROM {STAMP_TABLE} WHERE key = 'settings'")
        return json.loads(rows[0][0]) if rows else None


def write_stamp(path: Path, stamp: dict[str, Any]) -> None:
    """Record the settings a database is filled with (the only write outside pycolmap)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    con = sqlite3.connect(path, timeout=60)
    try:
        with con:
            con.execute(
                f"CREATE TABLE IF NOT EXISTS {STAMP_TABLE} "
                "(key TEXT PRIMARY KEY NOT NULL, value TEXT NOT NULL)"
            )
            con.execute(
                f"INSERT OR REPLACE INTO {STAMP_TABLE} VALUES ('settings', ?)",
                (json.dumps(stamp, sort_keys=True),),
            )
    finally:
        con.close()
