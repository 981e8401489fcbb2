"""``doppel-data discover`` and ``check-landmarks``: find and check landmark categories.

How the paper assembled its list: landmarks whose Commons category has direction-keyworded
subcategories. ``discover`` walks seed categories and searches the category namespace
(``list=search``) for phrases like "North facade of" in the supported languages; each hit
with a direction label names its parents as candidate landmarks. Every candidate is then
described by its direction subcategories: how many, files per direction, and whether two of
them face each other (a natural source of negatives).
"""

from __future__ import annotations

import logging
from collections import deque
from pathlib import Path
from typing import Any

from doppel_data.errors import DoppelError, UsageError
from doppel_data.labels.directions import detect, opposite
from doppel_data.labels.landmarks import read_landmarks
from doppel_data.scene.files import write_csv
from doppel_data.stages.discover.config import CheckConfig, DiscoverConfig
from doppel_data.web.api import MediaWikiAPI, connect
from doppel_data.web.http import Politeness, require_contact
from doppel_data.web.names import category_title, slug
from doppel_data.web.walk import Walker

log = logging.getLogger(__name__)

SEARCH_PHRASES = (
    "North facade of",
    "South facade of",
    "East facade of",
    "West facade of",
    "North side of",
    "Façade nord",
    "Façade sud",
    "Nordseite",
    "Südseite",
    "Nordfassade",
    "Westfassade",
    "Fachada norte",
    "Fachada sur",
    "Facciata nord",
    "Lato sud",
)
COLUMNS = [
    "category",
    "scene",
    "labelled_subcategories",
    "files_per_direction",
    "directions",
    "has_opposite",
]


def _api(api_url: str, contact: str | None) -> MediaWikiAPI:
    require_contact(api_url, contact)
    return connect(api_url, Politeness(contact=contact))


def describe(walker: Walker, page_id: int, title: str) -> dict:
    """A candidate's direction subcategories: counts, files per direction, opposites."""
    files: dict[str, int] = {}
    n = 0
    for sub, _ in walker.subcategories(page_id):
        label = detect(sub["title"].removeprefix("Category:")).label
        if label:
            n += 1
            count = int((sub.get("categoryinfo") or {}).get("files", 0))
            files[label] = files.get(label, 0) + max(0, count)
    labels = sorted(files)
    return {
        "category": title,
        "scene": slug(title),
        "labelled_subcategories": n,
        "files_per_direction": ";".join(f"{k}:{files[k]}" for k in labels),
        "directions": ";".join(labels),
        "has_opposite": any(opposite(a) in files for a in labels),
    }


def _search_hits(api: MediaWikiAPI, phrase: str, limit: int) -> list[str]:
    titles: list[str] = []
    for data in api.query(
        {
            "list": "search",
            "srsearch": phrase,
            "srnamespace": 14,
            "srlimit": min(limit, 500),
            "srwhat": "title",
        }
    ):
        titles += [h["title"] for h in data.get("query", {}).get("search", [])]
        if len(titles) >= limit:
            break
    return [t for t in titles[:limit] if detect(t.removeprefix("Category:")).label]


def _parents(api: MediaWikiAPI, titles: list[str]) -> dict[str, int]:
    """Parent categories (title -> page id) of direction categories, not labelled themselves."""
    out: dict[str, int] = {}
    for start in range(0, len(titles), 50):
        batch = "|".join(titles[start : start + 50])
        params = {"titles": batch, "prop": "categories", "clshow": "!hidden", "cllimit": "max"}
        pages, _ = api.query_pages(params)
        titles_up = {c["title"] for p in pages.values() for c in p.get("categories", [])}
        parents = [t for t in titles_up if not detect(t.removeprefix("Category:")).label]
        if parents:
            info, _ = api.query_pages({"titles": "|".join(sorted(parents)[:50])})
            out.update({p["title"]: p["pageid"] for p in info.values() if p.get("pageid")})
    return out


def run(config: DiscoverConfig, out: Path) -> Path:
    """Write the candidates CSV; returns its path."""
    if config.megascenes:
        from doppel_data.stages.discover import megascenes

        return megascenes.run(config, out)
    api = _api(config.api_url, config.contact)
    walker = Walker(api)
    candidates: dict[str, int] = {}
    for seed in config.seed:
        page, _ = walker.resolve(category_title(seed))
        queue = deque([(page["pageid"], page["title"], 0)])
        seen = {page["pageid"]}
        while queue:
            pid, title, depth = queue.popleft()
            candidates[title] = pid
            if depth >= config.max_depth:
                continue
            for sub, _ in walker.subcategories(pid):
                labelled = detect(sub["title"].removeprefix("Category:")).label
                if sub["pageid"] not in seen and not labelled:
                    seen.add(sub["pageid"])
                    queue.append((sub["pageid"], sub["title"], depth + 1))
    phrases = config.search or ([] if config.seed else list(SEARCH_PHRASES))
    for phrase in phrases:
        hits = _search_hits(api, phrase, config.limit)
        candidates.update(_parents(api, hits))
        log.info("'%s': %d direction categories", phrase, len(hits))
    rows = [describe(walker, pid, title) for title, pid in sorted(candidates.items())]
    rows = [r for r in rows if r["labelled_subcategories"] > 0]
    write_csv(out, rows, COLUMNS)
    log.info(
        "%d candidate landmarks (%d with opposite directions), %d API requests",
        len(rows),
        sum(r["has_opposite"] for r in rows),
        api.requests,
    )
    return out


class CheckFailed(DoppelError):
    exit_code = 1


CHECK_COLUMNS = [
    "exists",
    "resolved_title",
    "redirected",
    "direction_subcategories",
    "directions",
    "files_per_direction",
    "has_opposite",
]


def check(config: CheckConfig) -> Path:
    """Print, per row: exists, redirects, direction subcategories and files per direction;
    with ``--out``, the same as CSV (the list's columns, then these). Exit 1 when any is
    missing."""
    rows = read_landmarks(config.landmarks)
    api = None
    problems = []
    results: list[dict[str, Any]] = []
    for row in rows:
        category = row["category"]
        if row.get("source") == "megascenes":
            ref = row.get("megascenes_id") or category
            print(f"{row['scene']}: MegaScenes scene {ref}: not a wiki category; not checked")
            results.append({**row})
            continue
        if category.startswith(("synth:", "folder:")):
            ok = category.startswith("synth:") or Path(category[7:]).is_dir()
            print(f"{row['scene']}: {category}: {'ok' if ok else 'folder missing'}")
            results.append({**row, "exists": ok})
            if not ok:
                problems.append(row["scene"])
            continue
        api = api or _api(config.api_url, config.contact)
        found = _check_category(Walker(api), category)
        results.append({**row, **found})
        if not found["exists"]:
            print(f"{row['scene']}: {category}: MISSING")
            problems.append(row["scene"])
            continue
        red = f", redirects to Category:{found['resolved_title']}" if found["redirected"] else ""
        print(
            f"{row['scene']}: {category}: exists{red}; {found['direction_subcategories']} "
            f"direction subcategories ({found['files_per_direction'] or 'none'}), opposite: "
            f"{found['has_opposite']}"
        )
    if config.out is not None:
        write_csv(config.out, results, [*rows[0].keys(), *CHECK_COLUMNS] if rows else [])
    if problems:
        raise CheckFailed(f"{len(problems)}/{len(rows)} landmarks missing: {', '.join(problems)}")
    return config.out or config.landmarks


def _check_category(walker: Walker, category: str) -> dict:
    try:
        page, origin = walker.resolve(category_title(category))
    except UsageError:
        return {"exists": False}
    d = describe(walker, page["pageid"], page["title"])
    return {
        "exists": True,
        "resolved_title": page["title"].removeprefix("Category:"),
        "redirected": bool(origin),
        "direction_subcategories": d["labelled_subcategories"],
        "directions": d["directions"],
        "files_per_direction": d["files_per_direction"],
        "has_opposite": d["has_opposite"],
    }
