"""Hydrate's fetchers, one per source of a release's photos: Commons (at the recorded version,
through the wiki's API), MegaScenes (the bucket), local copies (``--local``), and mirrors made
again from their hydrated originals. Each places a photo only when its dHash is within the
release's threshold of the recorded one; the runner decides what to do with the rest."""

from __future__ import annotations

import hashlib
import io
import logging
import os
import shutil
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any
from urllib.parse import unquote

import pandas as pd

from doppel_data.bucket import layout
from doppel_data.bucket.roots import Root, open_root
from doppel_data.errors import DoppelError, RemoteError, UsageError
from doppel_data.images.hashes import dhash
from doppel_data.progress import progress_bar
from doppel_data.stages.hydrate import lookup
from doppel_data.stages.hydrate.config import HydrateConfig
from doppel_data.web.api import MediaWikiAPI
from doppel_data.web.http import (
    PoliteClient,
    politeness_of,
)

log = logging.getLogger(__name__)


def place(out: Path, path: str, data: bytes, recorded: str, threshold: int) -> str | None:
    """Write a photo to its manifest path if its dHash is within ``threshold`` of the
    recorded one; None, or why it was refused."""
    dest = out / "data" / path
    tmp = dest.with_name(f".tmp-{os.getpid()}-{dest.name}")
    tmp.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_bytes(data)
    try:
        distance = (dhash(tmp) ^ int(recorded, 16)).bit_count()
    except ValueError as e:
        tmp.unlink()
        return f"the file fetched does not decode ({e})"
    if distance > threshold:
        tmp.unlink()
        return f"dHash {distance} bits from the recorded one (threshold {threshold})"
    tmp.replace(dest)
    return None


def have(out: Path, path: str) -> bool:
    return (out / "data" / path).is_file()


def commons(
    config: HydrateConfig, api: MediaWikiAPI, rows: pd.DataFrame, out: Path, threshold: int
) -> dict[str, dict[str, Any]]:
    todo = rows[[not have(out, p) for p in rows["path"]]]
    results = {p: {"status": "fetched", "resumed": True} for p in rows["path"] if have(out, p)}
    found = lookup.locate(api, todo.to_dict("records"), out / ".state" / "hydrate")
    for f in found.values():
        if f.url:
            api.client.allow_host(f.url)
    jobs = [(r, found[r["title"]]) for r in todo.to_dict("records")]
    with (
        progress_bar("downloading", total=len(jobs)) as advance,
        ThreadPoolExecutor(max_workers=config.downloads) as pool,
    ):
        futures = [pool.submit(fetch_commons, api.client, r, f, out, threshold) for r, f in jobs]
        for fut in as_completed(futures):
            path, result = fut.result()
            results[path] = result
            advance(1)
    return results


def fetch_commons(
    client: PoliteClient, row: dict[str, Any], found: lookup.Found, out: Path, threshold: int
) -> tuple[str, dict[str, Any]]:
    if found.url is None:
        return row["path"], {"status": "missing", "reason": found.reason}
    try:
        with client.download_permit(found.url):
            resp = client.get(found.url)
    except RemoteError as e:
        return row["path"], {"status": "missing", "reason": str(e)}
    if resp.status_code != 200:
        return row["path"], {"status": "missing", "reason": f"HTTP {resp.status_code}"}
    refused = place(out, row["path"], resp.content, row["dhash"], threshold)
    if refused:
        return row["path"], {"status": "refused", "reason": refused}
    return row["path"], {"status": "older" if found.older else "fetched"}


def by_sha1(root: Path | None) -> dict[str, Path]:
    """Every file under ``root`` by its sha1 (links not followed)."""
    out: dict[str, Path] = {}
    if root is None:
        return out
    if not root.is_dir():
        raise UsageError(f"{root} is not a folder")
    for folder, _, files in os.walk(root):
        for name in files:
            path = Path(folder) / name
            out.setdefault(hashlib.sha1(path.read_bytes()).hexdigest(), path)
    return out


def others(
    config: HydrateConfig,
    rows: pd.DataFrame,
    out: Path,
    threshold: int,
) -> dict[str, dict[str, Any]]:
    """Local, synth and MegaDepth photos by sha1 from their folders; MegaScenes ones from
    the bucket."""
    results: dict[str, dict[str, Any]] = {}
    roots: dict[str, Root] = {}
    local = by_sha1(config.local) if (rows["source"] != "megadepth").any() else {}
    megadepth = by_sha1(config.megadepth) if (rows["source"] == "megadepth").any() else {}
    for row in rows.to_dict("records"):
        if have(out, row["path"]):
            results[row["path"]] = {"status": "fetched", "resumed": True}
            continue
        if row["source"] == "megascenes" and row.get("url"):
            results[row["path"]] = megascenes(config, row, out, threshold, roots)
            continue
        pool = megadepth if row["source"] == "megadepth" else local
        flag = "--megadepth" if row["source"] == "megadepth" else "--local"
        source = pool.get(row["sha1"])
        if source is None:
            why = f"no file with sha1 {row['sha1']} under {flag}"
            results[row["path"]] = {"status": "missing", "reason": why}
            continue
        dest = out / "data" / row["path"]
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, dest)
        results[row["path"]] = {"status": "fetched"}
    return results


def base_of(config: HydrateConfig, row: dict[str, Any]) -> str:
    """The root a MegaScenes photo comes from: the one its address names, or for a bare key
    ``--megascenes``."""
    address = unquote(str(row["url"]))
    key = layout.bucket_key(address)
    return address[: len(address) - len(key)] if address != key else config.megascenes


def megascenes(
    config: HydrateConfig, row: dict[str, Any], out: Path, threshold: int, roots: dict[str, Root]
) -> dict[str, Any]:
    """A MegaScenes photo through the bucket's roots (retried and resumed as an import
    fetches it): from the root its address names, or for a bare key from ``--megascenes``."""
    key, base = layout.bucket_key(unquote(str(row["url"]))), base_of(config, row)
    state = out / ".state" / "hydrate"
    tmp = state / "pictures" / f"{hashlib.sha1(key.encode()).hexdigest()[:20]}{Path(key).suffix}"
    try:
        if base not in roots:
            roots[base] = open_root(base, politeness_of(config), state / "bucket")
        roots[base].fetch(key, tmp)
    except DoppelError as e:  # not in the bucket, a root that is not there, a failing server
        return {"status": "missing", "reason": str(e)}
    refused = place(out, row["path"], tmp.read_bytes(), row["dhash"], threshold)
    tmp.unlink()
    return {"status": "refused", "reason": refused} if refused else {"status": "fetched"}


def mirrors(
    rows: pd.DataFrame, results: dict[str, dict[str, Any]], out: Path, threshold: int
) -> dict[str, dict[str, Any]]:
    """Each mirror made again from its hydrated original, checked like a download."""
    from PIL import Image, ImageOps

    done: dict[str, dict[str, Any]] = {}
    for row in rows.to_dict("records"):
        original = row["mirror_of"]
        if have(out, row["path"]):
            done[row["path"]] = {"status": "fetched", "resumed": True}
            continue
        if results.get(original, {}).get("status") not in ("fetched", "older"):
            done[row["path"]] = {"status": "missing", "reason": f"its original {original} is"}
            continue
        with Image.open(out / "data" / original) as im:
            flipped = ImageOps.mirror(im.convert("RGB"))
        buf = io.BytesIO()
        flipped.save(buf, "JPEG", quality=95)
        refused = place(out, row["path"], buf.getvalue(), row["dhash"], threshold)
        done[row["path"]] = (
            {"status": "refused", "reason": refused} if refused else {"status": "fetched"}
        )
    return done
