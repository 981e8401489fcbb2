"""Where each Commons photo of a release is now: the recorded version's thumbnail URL, found
by title in batches, or why there is none.

One ``imageinfo`` request answers 50 titles at one thumbnail width (the crawl's batch: at most
25 requests per 1,000 files). A file whose current version has another sha1 was re-uploaded
since the release: its history gives the older version with the recorded sha1, asked for 50
re-uploaded titles a request too. Answers are kept in the output's state folder, so a resumed
run asks again only what it never got an answer to.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from doppel_data.config import digest
from doppel_data.progress import progress_bar
from doppel_data.scene.files import write_bytes_atomic
from doppel_data.web.api import MediaWikiAPI

log = logging.getLogger(__name__)

BATCH = 50


@dataclass(frozen=True, kw_only=True)
class Found:
    """The recorded version of one photo: where its thumbnail is, or why it is not there."""

    url: str | None
    older: bool = False  # re-uploaded since: an older version
    reason: str | None = None  # missing: deleted, unknown, no version with the recorded sha1


def _ask(api: MediaWikiAPI, params: dict[str, Any], state: Path) -> list[dict[str, Any]]:
    """The pages of one query, from the state folder when a run asked it before."""
    path = state / f"{digest(params)}.json"
    if path.is_file():
        cached: list[dict[str, Any]] = json.loads(path.read_text())
        return cached
    pages, redirects = api.query_pages(params)
    out = list(pages.values())
    for page in out:  # the title asked for, when the file was renamed (a redirect)
        page["asked"] = next((a for a, b in redirects.items() if b == page.get("title")), None)
    write_bytes_atomic(path, json.dumps(out).encode())
    return out


def _params(titles: list[str], width: int, history: bool = False) -> dict[str, Any]:
    params = {
        "titles": "|".join(titles),
        "prop": "imageinfo",
        "iiprop": "sha1|url|timestamp|size|mime",
        "iiurlwidth": width,
        "redirects": 1,
    }
    if history:
        params["iilimit"] = "max"
    return params


def _version(infos: list[dict[str, Any]], sha1: str) -> dict[str, Any] | None:
    return next((ii for ii in infos if ii.get("sha1") == sha1), None)


def locate(api: MediaWikiAPI, wanted: list[dict[str, Any]], state: Path) -> dict[str, Found]:
    """Title -> :class:`Found` for the release rows ``wanted`` (title, sha1, width): the
    current versions 50 titles a request, then the histories of the re-uploaded ones, 50
    titles a request too (``iilimit`` counts versions per file)."""
    state.mkdir(parents=True, exist_ok=True)
    by_width: dict[int, list[dict[str, Any]]] = {}
    for row in wanted:
        by_width.setdefault(int(row["width"]), []).append(row)
    found: dict[str, Found] = {}
    with progress_bar("asking for versions", total=len(wanted)) as advance:
        for width, rows in sorted(by_width.items()):
            changed = []
            for batch in _batches(rows):
                pages = _pages(api, batch, width, state, history=False)
                for row in batch:
                    found[row["title"]] = _current(row, pages.get(row["title"]))
                    if found[row["title"]].reason == CHANGED:
                        changed.append(row)
                advance(len(batch))
            for batch in _batches(changed):
                pages = _pages(api, batch, width, state, history=True)
                for row in batch:
                    found[row["title"]] = _older(row, pages.get(row["title"]))
    return found


CHANGED = "re-uploaded since"


def _batches(rows: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
    return [rows[k : k + BATCH] for k in range(0, len(rows), BATCH)]


def _pages(
    api: MediaWikiAPI, batch: list[dict[str, Any]], width: int, state: Path, *, history: bool
) -> dict[str, dict[str, Any]]:
    """Title asked for -> its page (a renamed file is found under its old title)."""
    pages = _ask(api, _params([r["title"] for r in batch], width, history), state)
    return {str(p.get("asked") or p.get("title")): p for p in pages}


def _current(row: dict[str, Any], page: dict[str, Any] | None) -> Found:
    if page is None or page.get("missing") or not page.get("imageinfo"):
        return Found(url=None, reason="deleted or unknown on the wiki")
    current = page["imageinfo"][0]
    if current.get("sha1") == row["sha1"]:
        return Found(url=current.get("thumburl") or current.get("url"))
    return Found(url=None, reason=CHANGED)


def _older(row: dict[str, Any], page: dict[str, Any] | None) -> Found:
    old = _version((page or {}).get("imageinfo", []), row["sha1"])
    if old is None:
        return Found(url=None, reason="no version with the recorded sha1 (deleted revision?)")
    return Found(url=old.get("thumburl") or old.get("url"), older=True)
