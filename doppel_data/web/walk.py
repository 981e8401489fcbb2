"""Breadth-first walk of a category and its subcategories, with direction labels.

The Commons category graph has cycles and redirects: pages are visited once by page id,
hard redirects are resolved by the API, soft ``{{Category redirect|...}}`` pages are followed
to their target.
"""

from __future__ import annotations

import logging
import re
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from doppel_data.errors import UsageError
from doppel_data.labels.directions import Detection, detect
from doppel_data.labels.location import object_location
from doppel_data.labels.subjects import excluded
from doppel_data.web.api import MediaWikiAPI, category_page, page_text, subcategory_listing
from doppel_data.web.names import category_title

log = logging.getLogger(__name__)

_SOFT_TARGET = re.compile(
    r"\{\{\s*(?:category[ _]redirect|seecat|categoryredirect|cat[ _]redirect|catredirect)\s*\|"
    r"\s*(?:1\s*=\s*)?(?:\[\[)?\s*:?\s*(?:category\s*:)?\s*([^|}\]\n]+)",
    re.IGNORECASE,
)
MAX_SOFT_HOPS = 3


@dataclass(kw_only=True)
class CategoryNode:
    """One category reached by the walk."""

    page_id: int
    title: str
    depth: int
    parent_id: int | None
    redirect_from: str | None = None
    n_files: int = -1
    """Files the wiki counts in it (categoryinfo), -1 when unknown; 0 saves a request."""
    n_subcats: int = -1
    """Subcategories the wiki counts in it; -1 when unknown. 0 saves a request."""
    own: Detection = field(default_factory=lambda: Detection(label=None, rule=None))
    position: tuple[float, float] | None = None
    """The root's {{Object location}}, where its page has one (the landmark's position)."""
    label: str | None = None
    rule: str | None = None


def soft_redirect_target(wikitext: str) -> str | None:
    m = _SOFT_TARGET.search(wikitext)
    return category_title(m.group(1)) if m else None


class Walker:
    """Resolves categories (following redirects) and lists their subcategories."""

    def __init__(self, api: MediaWikiAPI) -> None:
        self.api = api

    def resolve(self, title: str) -> tuple[dict[str, Any], str | None]:
        """The page of a category after redirects, and the title it was reached from."""
        origin = None
        for _ in range(MAX_SOFT_HOPS + 1):
            pages, redirects = self.api.query_pages(category_page(title))
            page = next(iter(pages.values()), {})
            if redirects:
                origin = origin or title
            if page.get("missing") or page.get("invalid"):
                if (page.get("categoryinfo") or {}).get("size", 0) > 0 and not page.get("invalid"):
                    return page, origin  # members but no description page: still a category
                raise UsageError(f"{title} does not exist on {self.api.url}; check the spelling")
            target = soft_redirect_target(page_text(page)) if page.get("templates") else None
            if not target:
                return page, origin
            origin, title = origin or title, target
        raise UsageError(f"{title}: more than {MAX_SOFT_HOPS} category redirects in a row")

    def subcategories(self, page_id: int) -> list[tuple[dict[str, Any], str | None]]:
        """Subcategory pages (redirects followed) of one category, in title order."""
        pages, redirects = self.api.query_pages(subcategory_listing(page_id))
        back = {to: frm for frm, to in redirects.items()}
        out = []
        for page in sorted(pages.values(), key=lambda p: p["title"]):
            if page.get("missing") or page.get("ns") != 14:
                continue
            if page.get("templates"):
                target, origin = self.resolve(page["title"])
                out.append((target, back.get(page["title"], origin)))
            else:
                out.append((page, back.get(page["title"])))
        return out


def _n_files(page: dict[str, Any]) -> int:
    info = page.get("categoryinfo")
    return int(info.get("files", -1)) if info else -1


def _n_subcats(page: dict[str, Any]) -> int:
    info = page.get("categoryinfo")
    return int(info.get("subcats", -1)) if info else -1


def walk(
    api: MediaWikiAPI,
    root: str,
    *,
    max_depth: int,
    overrides: dict[str, str | None],
    trust_counts: bool = True,
) -> tuple[list[CategoryNode], list[tuple[int, int]]]:
    """All categories under ``root`` (breadth-first, each once) and the parent->child edges."""
    walker = Walker(api)
    page, origin = walker.resolve(category_title(root))
    nodes = {
        page["pageid"]: CategoryNode(
            page_id=page["pageid"],
            title=page["title"],
            depth=0,
            parent_id=None,
            redirect_from=origin,
            n_files=_n_files(page),
            n_subcats=_n_subcats(page),
            position=object_location(page_text(page)),
        )
    }
    edges: list[tuple[int, int]] = []
    queue = deque([nodes[page["pageid"]]])
    while queue:
        node = queue.popleft()
        if node.depth >= max_depth or (node.n_subcats == 0 and trust_counts):
            continue
        for sub, origin in walker.subcategories(node.page_id):
            pid = sub["pageid"]
            if pid != node.page_id:
                edges.append((node.page_id, pid))
            if pid in nodes:
                continue
            child = CategoryNode(
                page_id=pid,
                title=sub["title"],
                depth=node.depth + 1,
                parent_id=node.page_id,
                redirect_from=origin,
                n_files=_n_files(sub),
                n_subcats=_n_subcats(sub),
            )
            nodes[pid] = child
            queue.append(child)
    ordered = sorted(nodes.values(), key=lambda n: (n.depth, n.title))
    label_tree(ordered, edges, overrides)
    log.info("walked %d categories (max depth %d) under %s", len(ordered), max_depth, page["title"])
    return ordered, edges


def label_tree(
    nodes: list[CategoryNode], edges: list[tuple[int, int]], overrides: dict[str, str | None]
) -> None:
    """Own labels from names (or overrides; none for the categories
    :func:`doppel_data.labels.subjects.excluded` names), then inheritance from shallower
    parents."""
    by_id = {n.page_id: n for n in nodes}
    parents: dict[int, list[int]] = {}
    for parent, child in edges:
        parents.setdefault(child, []).append(parent)
    for node in sorted(nodes, key=lambda n: n.depth):
        key = node.title.removeprefix("Category:")
        if key in overrides:
            label = overrides[key]
            node.own = Detection(label=label, rule=f"override: {label or 'none'}")
        elif why := excluded(key):
            node.own = Detection(label=None, rule=f"excluded: {why}")
        else:
            node.own = detect(key)
        if node.own.label or node.own.rule:
            node.label, node.rule = node.own.label, node.own.rule
            continue
        above = [by_id[p] for p in parents.get(node.page_id, []) if by_id[p].depth < node.depth]
        labels = {p.label for p in above if p.label}
        if len(labels) == 1:
            src = next(p for p in above if p.label)
            node.label, node.rule = src.label, f"inherited from {src.title}"
        elif labels:
            node.rule = "conflicting parents: " + ", ".join(sorted(labels))
