"""The crawl's resume state: one SQLite file, committed after every unit of work.

A crawl killed at any moment loses at most the unit in flight: a category listing is stored
in one transaction with its "listed" mark, a download is renamed into place before its row is
committed (a file found without its row is checked by decoding it and adopted, not fetched
again). SQLite's journal makes each commit all-or-nothing.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS categories (
    page_id INTEGER PRIMARY KEY, title TEXT NOT NULL, depth INTEGER NOT NULL,
    parent_id INTEGER, redirect_from TEXT, own_label TEXT, own_rule TEXT,
    label TEXT, rule TEXT, n_files INTEGER, n_subcats INTEGER, listed INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS edges (parent INTEGER, child INTEGER, PRIMARY KEY (parent, child));
CREATE TABLE IF NOT EXISTS files (page_id INTEGER PRIMARY KEY, info TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS members (
    category INTEGER, page_id INTEGER, PRIMARY KEY (category, page_id)
);
CREATE TABLE IF NOT EXISTS downloads (
    sha1 TEXT PRIMARY KEY, variant TEXT NOT NULL, status TEXT NOT NULL, reason TEXT,
    local_path TEXT, local_width INTEGER, local_height INTEGER,
    local_bytes INTEGER, dhash TEXT
);
"""
DOWNLOAD_COLUMNS = (
    "sha1",
    "variant",
    "status",
    "reason",
    "local_path",
    "local_width",
    "local_height",
    "local_bytes",
    "dhash",
)


class CrawlState:
    """Resume state of one scene's crawl."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(path, isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")  # WAL: a killed process loses nothing
        self.db.executescript(_SCHEMA)
        self._add_columns()

    def _add_columns(self) -> None:
        """A state from before downloads kept their file's size and dHash gets the columns,
        empty for what it downloaded (split hashes those photos itself)."""
        have = {row[1] for row in self.db.execute("PRAGMA table_info(downloads)")}
        for name, kind in (("local_bytes", "INTEGER"), ("dhash", "TEXT")):
            if name not in have:
                self.db.execute(f"ALTER TABLE downloads ADD COLUMN {name} {kind}")

    def close(self) -> None:
        self.db.close()

    def get_meta(self, key: str) -> str | None:
        row = self.db.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
        return row[0] if row else None

    def set_meta(self, key: str, value: str) -> None:
        self.db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))

    def reset_listing(self) -> None:
        """Forget the walk and listings (their parameters changed); keep downloads."""
        with self.db:
            self.db.execute("BEGIN")
            for table in ("categories", "edges", "files", "members"):
                self.db.execute(f"DELETE FROM {table}")
            self.db.execute("DELETE FROM meta WHERE key='walked'")

    def save_walk(self, nodes: list[Any], edges: list[tuple[int, int]]) -> None:
        with self.db:
            self.db.execute("BEGIN")
            self.db.execute("DELETE FROM categories")
            self.db.execute("DELETE FROM edges")
            self.db.executemany(
                "INSERT INTO categories VALUES (?,?,?,?,?,?,?,?,?,?,?,0)",
                [
                    (
                        n.page_id,
                        n.title,
                        n.depth,
                        n.parent_id,
                        n.redirect_from,
                        n.own.label,
                        n.own.rule,
                        n.label,
                        n.rule,
                        n.n_files,
                        n.n_subcats,
                    )
                    for n in nodes
                ],
            )
            self.db.executemany("INSERT OR IGNORE INTO edges VALUES (?,?)", edges)
            self.db.execute("INSERT OR REPLACE INTO meta VALUES ('walked', '1')")

    def walked(self) -> bool:
        return self.get_meta("walked") == "1"

    def categories(self) -> list[dict[str, Any]]:
        cur = self.db.execute("SELECT * FROM categories ORDER BY depth, title")
        cols = [c[0] for c in cur.description]
        return [dict(zip(cols, row, strict=True)) for row in cur]

    def save_listing(self, category: int, files: list[dict[str, Any]]) -> None:
        """Files of one category and its "listed" mark, in one transaction."""
        with self.db:
            self.db.execute("BEGIN")
            self.db.executemany(
                "INSERT OR REPLACE INTO files VALUES (?, ?)",
                [(f["pageid"], json.dumps(f, sort_keys=True)) for f in files],
            )
            self.db.executemany(
                "INSERT OR IGNORE INTO members VALUES (?, ?)",
                [(category, f["pageid"]) for f in files],
            )
            self.db.execute("UPDATE categories SET listed=1 WHERE page_id=?", (category,))

    def files(self) -> dict[int, dict[str, Any]]:
        return {pid: json.loads(info) for pid, info in self.db.execute("SELECT * FROM files")}

    def members(self) -> dict[int, list[int]]:
        """File page id -> the category page ids it was listed under."""
        out: dict[int, list[int]] = {}
        for category, pid in self.db.execute("SELECT category, page_id FROM members"):
            out.setdefault(pid, []).append(category)
        return out

    def downloads(self) -> dict[str, dict[str, Any]]:
        cur = self.db.execute("SELECT * FROM downloads")
        cols = [c[0] for c in cur.description]
        return {row[0]: dict(zip(cols, row, strict=True)) for row in cur}

    def save_download(self, sha1: str, variant: str, result: dict[str, Any]) -> None:
        values = {"sha1": sha1, "variant": variant} | result
        self.db.execute(
            f"INSERT OR REPLACE INTO downloads ({', '.join(DOWNLOAD_COLUMNS)}) "
            f"VALUES ({', '.join('?' * len(DOWNLOAD_COLUMNS))})",
            tuple(values.get(c) for c in DOWNLOAD_COLUMNS),
        )
