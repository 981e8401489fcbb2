"""What a crawl found: the categories table, counts by status and reason, the dry-run tree."""

from __future__ import annotations

import logging
import re
from collections import Counter
from typing import Any

import pyarrow as pa

from doppel_data.scene import schemas
from doppel_data.stages.crawl.state import CrawlState
from doppel_data.web.walk import CategoryNode

log = logging.getLogger(__name__)


def categories_table(scene: str, state: CrawlState) -> pa.Table:
    counts = Counter(c for cs in state.members().values() for c in cs)
    rows = [
        {
            **{k: c[k] for k in schemas.CATEGORIES.names if k in c},
            "scene": scene,
            "n_files": counts.get(c["page_id"], 0),
        }
        for c in state.categories()
    ]
    return pa.Table.from_pylist(rows, schema=schemas.CATEGORIES)


def summarize(rows: list[dict[str, Any]], api_requests: int) -> dict[str, Any]:
    """Log the crawl's outcome with counts; the same numbers go into the done marker."""
    status = Counter(r["status"] for r in rows)
    skipped = Counter(_reason_kind(r["reason"]) for r in rows if r["status"] == "skipped")
    failed = Counter(_reason_kind(r["reason"]) for r in rows if r["status"] == "failed")
    labelled = Counter(r["direction"] for r in rows if r["status"] == "ok")
    n = len(rows)
    log.info(
        "found %s files: %s ok, %s skipped, %s failed (%s API requests)",
        f"{n:,}",
        f"{status['ok']:,}",
        f"{status['skipped']:,}",
        f"{status['failed']:,}",
        f"{api_requests:,}",
    )
    for reason, k in skipped.most_common():
        log.info("  skipped %s/%s: %s", f"{k:,}", f"{n:,}", reason)
    for reason, k in failed.most_common():
        log.info("  failed %s/%s: %s", f"{k:,}", f"{n:,}", reason)
    return {
        "files": n,
        "status": dict(status),
        "skipped": dict(skipped),
        "failed": dict(failed),
        "directions": {str(k): v for k, v in labelled.items()},
    }


def _reason_kind(reason: str | None) -> str:
    """Group reasons for the summary: drop the per-file parts (ids, URLs, sizes)."""
    reason = reason or "unknown"
    reason = re.sub(r"(commons:\d+|https?://\S+|\d+x\d+|: Category:.*)", "…", reason)
    return reason.replace(" for …", "")[:100]


def print_tree(nodes: list[CategoryNode]) -> None:
    """The dry run's view: the tree, each category's label and why, and counts."""
    from rich.console import Console
    from rich.markup import escape
    from rich.tree import Tree

    root = nodes[0]
    by_parent: dict[int | None, list[CategoryNode]] = {}
    for node in nodes:
        by_parent.setdefault(node.parent_id, []).append(node)

    def text(node: CategoryNode) -> str:
        label = f"[bold]{node.label}[/]" if node.label else "[dim]no label[/]"
        why = f" [dim]({escape(node.rule)})[/]" if node.rule else ""
        red = f" [dim]<- {node.redirect_from}[/]" if node.redirect_from else ""
        files = node.n_files if node.n_files >= 0 else "?"
        return f"{node.title}{red}: {files} files, {label}{why}"

    tree = Tree(text(root))

    def add(branch: Tree, node: CategoryNode) -> None:
        for child in sorted(by_parent.get(node.page_id, []), key=lambda n: n.title):
            add(branch.add(text(child)), child)

    add(tree, root)
    console = Console()
    console.print(tree)
    labels = Counter(n.label for n in nodes if n.label)
    files = sum(max(0, n.n_files) for n in nodes)
    per = ", ".join(f"{k} {v}" for k, v in sorted(labels.items())) or "none"
    console.print(f"{len(nodes)} categories, {files} files listed in them; labels: {per}")
