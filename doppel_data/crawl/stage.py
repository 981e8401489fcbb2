"""Stage 1, ``doppel-data crawl``: a Commons category tree -> labelled images on disk.

Writes ``DIR/<scene>/images/``, ``images.parquet``, ``categories.parquet`` and, last,
``crawl.done.json``. Resume state lives in ``DIR/<scene>/.state/crawl.sqlite``
(see :mod:`doppel_data.crawl.state` and docs/crawl.md).
"""

from __future__ import annotations

import csv
import hashlib
import html
import json
import logging
import re
import unicodedata
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pyarrow as pa

from doppel_data import __version__, schemas
from doppel_data.config import fingerprint, option
from doppel_data.crawl.api import MediaWikiAPI
from doppel_data.crawl.download import RASTER_MIMES, DownloadJob, adopt, fetch
from doppel_data.crawl.state import CrawlState
from doppel_data.crawl.walk import CategoryNode, category_title, walk
from doppel_data.directions import LABELS
from doppel_data.errors import UsageError
from doppel_data.http import LocalGate, PoliteClient, Politeness, is_wikimedia, require_contact
from doppel_data.parquet_io import write_json, write_table
from doppel_data.progress import progress_bar

log = logging.getLogger(__name__)

COMMONS_API = "https://commons.wikimedia.org/w/api.php"
THUMB_STEPS = (250, 330, 500, 960, 1280, 1920, 3840)
LIST_BATCH = 50  # the API renders at most 50 thumbnails URLs a request
DONE = "crawl.done.json"


@dataclass(kw_only=True)
class CrawlConfig:
    """What to crawl and how politely."""

    category: str = option(help="Commons category to crawl, with or without 'Category:'.",
                           argument=True)  # fmt: skip
    api_url: str = option(COMMONS_API, help="api.php of the wiki to crawl.")
    contact: str | None = option(
        None,
        envvar="DOPPEL_DATA_CONTACT",
        help="E-mail or URL for the User-Agent; required on Wikimedia hosts.",
    )
    scene: str | None = option(None, help="Scene folder name (default: a slug of the category).")
    width: int = option(1280, help=f"Thumbnail width, one of {', '.join(map(str, THUMB_STEPS))}.")
    original: bool = option(False, help="Download originals (sha1-checked) instead of thumbnails.")
    max_depth: int = option(4, help="How deep to follow subcategories (0: the category only).")
    max_images: int | None = option(None, help="Download at most this many images.")
    all_images: bool = option(False, help="Also download images without a direction label.")
    directions: Path | None = option(
        None, help="CSV of category,direction overriding detection (empty direction: none)."
    )
    dry_run: bool = option(False, help="Print the category tree with labels and counts; no files.")
    downloads: int = option(2, help="Downloads at once (at most 2 on Wikimedia hosts).")
    max_pixels: int = option(60_000_000, help="Refuse images with more pixels (bomb guard).")
    timeout: float = option(30.0, help="Seconds before one request times out.")
    retries: int = option(5, help="Retries of a request that failed transiently.")
    retry_failed: bool = option(False, help="Fetch again downloads recorded as failed.")
    force: bool = option(False, help="List the categories again even if a finished crawl exists.")
    trust_counts: bool = option(
        True, help="Send no request for categories the wiki counts as empty (counts can drift)."
    )


def slug(text: str) -> str:
    """A folder name: ``Category:Arc de Triomphe de l'Étoile`` -> ``arc_de_triomphe_de_l_etoile``"""
    text = category_title(text).removeprefix("Category:")
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode()
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_") or "scene"


def validate(config: CrawlConfig) -> None:
    """Refuse settings that would get us blocked or that can't work, before any request."""
    if not config.original and config.width not in THUMB_STEPS:
        steps = ", ".join(map(str, THUMB_STEPS))
        raise UsageError(
            f"--width {config.width} is not a Wikimedia standard thumbnail width ({steps}); "
            "Commons answers 429 for other widths. Pick one of them or use --original."
        )
    if config.downloads < 1 or (is_wikimedia(config.api_url) and config.downloads > 2):
        raise UsageError("--downloads must be 1 or 2 on Wikimedia hosts (their policy), and >= 1")
    if config.max_depth < 0:
        raise UsageError("--max-depth must be >= 0")
    require_contact(config.api_url, config.contact)


def read_overrides(path: Path | None) -> dict[str, str | None]:
    """``category,direction`` rows; an empty direction (or "none") removes a label."""
    if path is None:
        return {}
    if not path.is_file():
        raise UsageError(f"--directions {path}: no such file")
    out: dict[str, str | None] = {}
    with open(path, newline="", encoding="utf-8") as f:
        for n, row in enumerate(csv.reader(f), 1):
            if not row or row[0].startswith("#") or row[0].strip().lower() == "category":
                continue
            label = (row[1] if len(row) > 1 else "").strip().lower() or None
            if label == "none":
                label = None
            if label is not None and label not in LABELS:
                raise UsageError(f"{path}:{n}: unknown direction {label!r}; use one of {LABELS}")
            out[category_title(row[0]).removeprefix("Category:")] = label
    return out


def run(config: CrawlConfig, out_dir: Path, *, gate: LocalGate | None = None) -> Path:
    """Crawl one category into ``out_dir/<scene>``; returns the scene folder. ``gate`` shares
    the politeness permits with other crawls (a build; see doppel_data.build)."""
    validate(config)
    overrides = read_overrides(config.directions)
    scene = config.scene or slug(config.category)
    scene_dir = out_dir / scene
    params = _params(config, overrides)
    client = PoliteClient(
        Politeness(
            contact=config.contact,
            timeout_s=config.timeout,
            max_retries=config.retries,
            max_downloads=config.downloads,
        ),
        allowed_hosts={urlsplit(config.api_url).hostname or ""},
        gate=gate,
    )
    api = MediaWikiAPI(config.api_url, client)
    if config.dry_run:
        nodes, _ = _walk(config, api, overrides)
        print_tree(nodes)
        return scene_dir
    marker = scene_dir / DONE
    if marker.exists() and not config.force and _read_params(marker) == params:
        log.info("%s already crawled with these settings (use --force to list again)", scene)
        return scene_dir
    state = CrawlState(scene_dir / ".state" / "crawl.sqlite")
    try:
        return _crawl(config, scene, scene_dir, state, api, overrides, params)
    finally:
        state.close()


def _walk(config: CrawlConfig, api: MediaWikiAPI, overrides: dict[str, str | None]):
    return walk(api, config.category, max_depth=config.max_depth, overrides=overrides,
                trust_counts=config.trust_counts)  # fmt: skip


def _params(config: CrawlConfig, overrides: dict[str, str | None]) -> dict[str, Any]:
    keys = ("category", "api_url", "max_depth", "width", "original", "trust_counts", "max_images",
            "all_images")  # fmt: skip
    return {
        "listing": fingerprint(config, keys=keys[:6]),
        "settings": fingerprint(config, keys=keys),
        "overrides": hashlib.sha256(repr(sorted(overrides.items())).encode()).hexdigest()[:16],
    }


def _read_params(marker: Path) -> dict[str, Any] | None:
    try:
        return json.loads(marker.read_text()).get("params")
    except (OSError, ValueError):
        return None


def _crawl(
    config: CrawlConfig,
    scene: str,
    scene_dir: Path,
    state: CrawlState,
    api: MediaWikiAPI,
    overrides: dict[str, str | None],
    params: dict[str, Any],
) -> Path:
    (scene_dir / DONE).unlink(missing_ok=True)
    for tmp in (scene_dir / "images").glob(".tmp-*"):
        tmp.unlink()  # partial downloads of a killed run
    listing_key = f"{params['listing']}:{params['overrides']}"
    if state.get_meta("listing") != listing_key or config.force:
        state.reset_listing()
        state.set_meta("listing", listing_key)
    if not state.walked():
        state.save_walk(*_walk(config, api, overrides))
    list_files(config, state, api)
    rows, jobs = plan(config, scene, state)
    download_all(config, state, api.client, jobs, scene_dir)
    rows = finish_rows(rows, state.downloads())
    write_table(pa.Table.from_pylist(rows, schema=schemas.IMAGES), scene_dir / "images.parquet")
    write_table(categories_table(scene, state), scene_dir / "categories.parquet")
    counts = summarize(rows, api)
    write_json(
        scene_dir / DONE,
        {"params": params, "counts": counts, "version": __version__, "api_requests": api.requests},
    )
    return scene_dir


def list_files(config: CrawlConfig, state: CrawlState, api: MediaWikiAPI) -> None:
    """Every file of every category not listed yet; one transaction a category."""
    todo = [c for c in state.categories() if not c["listed"]]
    with progress_bar("listing categories", total=len(todo)) as advance:
        for cat in todo:
            if cat["n_files"] == 0 and config.trust_counts:  # the wiki's own count says empty
                state.save_listing(cat["page_id"], [])
                advance(1)
                continue
            params: dict[str, Any] = {
                "generator": "categorymembers",
                "gcmpageid": cat["page_id"],
                "gcmtype": "file",
                "gcmlimit": LIST_BATCH if not config.original else "max",
                "prop": "imageinfo",
                "iiprop": "url|sha1|size|mime|extmetadata",
                "iiextmetadatafilter": "LicenseShortName|LicenseUrl|Artist",
            }
            if not config.original:
                params["iiurlwidth"] = config.width
            pages, _ = api.query_pages(params)
            files = [p for pid, p in sorted(pages.items()) if pid > 0 and p.get("ns") == 6]
            for f in files:
                for ii in f.get("imageinfo", [])[:1]:
                    for key in ("url", "thumburl"):
                        if ii.get(key):
                            api.client.allow_host(ii[key])
            state.save_listing(cat["page_id"], files)
            advance(1)
    if todo:
        log.info("listed %d categories", len(todo))


def _plain(value: Any) -> str | None:
    """extmetadata values are HTML fragments: keep the text."""
    if isinstance(value, dict):
        value = value.get("value")
    if value is None:
        return None
    text = html.unescape(re.sub(r"<[^>]+>", "", str(value)))
    return re.sub(r"\s+", " ", text).strip() or None


def image_labels(
    files: dict[int, dict], members: dict[int, list[int]], cats: dict[int, dict]
) -> dict[int, tuple[str | None, str | None]]:
    """Label and rule per file page; a photo reached under two labels (even as the same
    bytes under another title) gets none."""
    by_page: dict[int, dict[str, str]] = {}
    for pid in files:
        found: dict[str, str] = {}
        for cid in sorted(members.get(pid, []), key=lambda c: cats[c]["title"]):
            c = cats[cid]
            if c["label"]:
                found.setdefault(c["label"], f"{c['title']}: {c['rule']}")
        by_page[pid] = found
    by_sha1: dict[str, dict[str, str]] = {}
    for pid, info in files.items():
        sha1 = _ii(info).get("sha1")
        if sha1:
            for label, rule in by_page[pid].items():
                by_sha1.setdefault(sha1, {}).setdefault(label, rule)
    out = {}
    for pid, info in files.items():
        sha1 = _ii(info).get("sha1")
        found = by_sha1.get(sha1, by_page[pid]) if sha1 else by_page[pid]
        if len(found) == 1:
            out[pid] = next(iter(found.items()))
        elif found:
            out[pid] = (None, "conflicting labels: " + "; ".join(found.values()))
        else:
            out[pid] = (None, None)
    return out


def _ii(info: dict) -> dict:
    return (info.get("imageinfo") or [{}])[0]


def plan(
    config: CrawlConfig, scene: str, state: CrawlState
) -> tuple[list[dict[str, Any]], dict[str, DownloadJob]]:
    """One row per file page, and the downloads still to do (one per sha1)."""
    files, members = state.files(), state.members()
    cats = {c["page_id"]: c for c in state.categories()}
    labels = image_labels(files, members, cats)
    variant = "original" if config.original else f"w{config.width}"
    done = state.downloads()
    rows: list[dict[str, Any]] = []
    jobs: dict[str, DownloadJob] = {}
    first_of_sha1: dict[str, int] = {}
    for pid in sorted(files):
        info, ii = files[pid], _ii(files[pid])
        direction, rule = labels[pid]
        meta = ii.get("extmetadata") or {}
        row = {
            "scene": scene, "image_id": f"commons:{pid}", "page_id": pid,
            "title": info["title"], "sha1": ii.get("sha1"), "mime": ii.get("mime"),
            "width": ii.get("width"), "height": ii.get("height"), "size_bytes": ii.get("size"),
            "url": ii.get("url"), "thumb_url": ii.get("thumburl") if not config.original else None,
            "description_url": ii.get("descriptionurl"), "local_path": None,
            "local_width": None, "local_height": None,
            "categories": sorted(cats[c]["title"] for c in members.get(pid, [])),
            "direction": direction, "direction_rule": rule,
            "license": _plain(meta.get("LicenseShortName")),
            "license_url": _plain(meta.get("LicenseUrl")), "artist": _plain(meta.get("Artist")),
            "status": "skipped", "reason": None,
        }  # fmt: skip
        row["reason"] = _skip_reason(config, row, direction, rule)
        sha1 = row["sha1"]
        if row["reason"] is None and sha1 in first_of_sha1:
            row["reason"] = f"same file as commons:{first_of_sha1[sha1]}"
            row["_same_as"] = sha1
        elif row["reason"] is None:
            if config.max_images is not None and len(first_of_sha1) >= config.max_images:
                row["reason"] = f"over --max-images {config.max_images}"
            else:
                first_of_sha1[sha1] = pid
                row["_download"] = sha1
                prev = done.get(sha1)
                redo = prev is None or prev["variant"] != variant
                redo = redo or (prev["status"] == "failed" and config.retry_failed)
                if redo:
                    url = ii["url"] if config.original else ii.get("thumburl") or ii["url"]
                    jobs[sha1] = DownloadJob(sha1=sha1, url=url, check_sha1=config.original)
        rows.append(row)
    return rows, jobs


def _skip_reason(
    config: CrawlConfig, row: dict[str, Any], direction: str | None, rule: str | None
) -> str | None:
    if not row["url"] or not row["sha1"]:
        return "no file on the server (description page only)"
    if row["mime"] not in RASTER_MIMES:
        return f"not a raster photo ({row['mime']})"
    if direction is None and not config.all_images:
        return rule or "no direction label"
    if config.original and (row["width"] or 0) * (row["height"] or 0) > config.max_pixels:
        return f"{row['width']}x{row['height']} is over the {config.max_pixels:,} pixel cap"
    return None


def download_all(
    config: CrawlConfig,
    state: CrawlState,
    client: PoliteClient,
    jobs: dict[str, DownloadJob],
    scene_dir: Path,
) -> None:
    """Fetch what is missing, at most ``config.downloads`` at once; each result committed."""
    images = scene_dir / "images"
    images.mkdir(parents=True, exist_ok=True)
    variant = "original" if config.original else f"w{config.width}"
    todo = []
    for sha1, job in sorted(jobs.items()):
        existing = sorted(images.glob(f"{sha1}.*"))
        adopted = adopt(existing[0], config.max_pixels) if existing else None
        if adopted:
            adopted["local_path"] = f"images/{existing[0].name}"
            state.save_download(sha1, variant, adopted)
        else:
            todo.append(job)
    if len(todo) < len(jobs):
        log.info("adopted %d files already on disk", len(jobs) - len(todo))
    with (
        progress_bar("downloading", total=len(todo)) as advance,
        ThreadPoolExecutor(max_workers=config.downloads) as pool,
    ):
        futures = {pool.submit(fetch, client, job, images, config.max_pixels): job for job in todo}
        for fut in as_completed(futures):
            state.save_download(futures[fut].sha1, variant, fut.result())
            advance(1)


def finish_rows(rows: list[dict[str, Any]], done: dict[str, dict]) -> list[dict[str, Any]]:
    """Fill download results into the rows; duplicates point at the file downloaded once."""
    for row in rows:
        sha1 = row.pop("_download", None) or row.pop("_same_as", None)
        if sha1 is None or sha1 not in done:
            continue
        result = done[sha1]
        row["local_path"] = result["local_path"]
        row["local_width"], row["local_height"] = result["local_width"], result["local_height"]
        if row["reason"] is None:
            row["status"], row["reason"] = result["status"], result["reason"]
    return rows


def categories_table(scene: str, state: CrawlState) -> pa.Table:
    counts = Counter(c for cs in state.members().values() for c in cs)
    rows = [
        {**{k: c[k] for k in schemas.CATEGORIES.names if k in c}, "scene": scene,
         "n_files": counts.get(c["page_id"], 0)}
        for c in state.categories()
    ]  # fmt: skip
    return pa.Table.from_pylist(rows, schema=schemas.CATEGORIES)


def summarize(rows: list[dict[str, Any]], api: MediaWikiAPI) -> dict[str, Any]:
    """Log the crawl's outcome with counts; the same numbers go into the done marker."""
    status = Counter(r["status"] for r in rows)
    skipped = Counter(_reason_kind(r["reason"]) for r in rows if r["status"] == "skipped")
    failed = Counter(_reason_kind(r["reason"]) for r in rows if r["status"] == "failed")
    labelled = Counter(r["direction"] for r in rows if r["status"] == "ok")
    n = len(rows)
    log.info(
        "found %s files: %s ok, %s skipped, %s failed (%s API requests)",
        f"{n:,}", f"{status['ok']:,}", f"{status['skipped']:,}", f"{status['failed']:,}",
        f"{api.requests:,}",
    )  # fmt: skip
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
