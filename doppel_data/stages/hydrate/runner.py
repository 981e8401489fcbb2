"""``doppel-data hydrate RELEASE --out DIR``: an ids release (export --format ids) made whole.

Every photo is fetched at the version the release names and checked before it is kept:
Commons photos by title (:mod:`.lookup`: the current version when its sha1 is the
recorded one, else the older version with that sha1), at the recorded thumbnail width, the
thumbnail's dHash within the release's threshold of the recorded one (thumbnails are
re-rendered: their bytes may differ); MegaScenes photos from their bucket address; local and
MegaDepth photos from ``--local`` and ``--megadepth``, by sha1; mirrors mirrored again from
their hydrated original. DIR is a manifest folder in the project's layout (the sets, the
card, each scene's ``images.parquet`` from the credits), and ``hydration.json`` says what was
fetched, fetched at an older version, missing (with the pairs that need it) or refused.
Photos are written to their final path atomically: a killed run resumes and fetches nothing
twice.
"""

from __future__ import annotations

import datetime
import json
import logging
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa

from doppel_data import registry
from doppel_data.errors import DoppelError, UsageError
from doppel_data.publish.manifest import SETS, rewrite_sets
from doppel_data.scene import checksums, paths, schemas
from doppel_data.scene.files import read_table, write_json, write_table
from doppel_data.scene.folder import parse_manifest_path
from doppel_data.stages.hydrate import fetchers
from doppel_data.stages.hydrate.config import HydrateConfig
from doppel_data.version import __version__
from doppel_data.web import reach
from doppel_data.web.api import MediaWikiAPI, connect
from doppel_data.web.http import (
    is_wikimedia,
    politeness_of,
    require_contact,
    user_agent,
)

log = logging.getLogger(__name__)

REPORT = "hydration.json"
DEFAULT_THRESHOLD = 6


class Incomplete(DoppelError):
    """Photos missing or refused, and no --drop-missing: exit 1 with the counts."""

    exit_code = 1


def _release(folder: Path) -> tuple[pd.DataFrame, dict[str, pd.DataFrame], dict[str, Any]]:
    """The release's photos, sets and card, checked to be an ids release."""
    photos = folder / "images.parquet"
    if not folder.is_dir() or not photos.is_file() or not (folder / "manifest").is_dir():
        raise UsageError(f"{folder}: not an ids release (export --format ids writes one)")
    read = ["images.parquet", *(f"manifest/{s}.parquet" for s in SETS)]
    needs = [r for r in [*read, "card.json"] if (folder / r).is_file()]
    checksums.verify(folder, what="the release", needs=needs)  # someone else's: untrusted
    sets = {
        s: read_table(folder / "manifest" / f"{s}.parquet").to_pandas()
        for s in SETS
        if (folder / "manifest" / f"{s}.parquet").is_file()
    }
    card = (
        json.loads((folder / "card.json").read_text()) if (folder / "card.json").is_file() else {}
    )
    return read_table(photos).to_pandas(), sets, card


def _check(config: HydrateConfig, photos: pd.DataFrame) -> None:
    """The crawl's manners, where the release has Commons photos to ask the wiki for; then
    every host the photos need answers, or the run ends in one line (exit 3)."""
    bucket = photos[photos["source"] == "megascenes"]
    hosts = [fetchers.base_of(config, row) for row in bucket.to_dict("records")]
    if (photos["source"] == "commons").any():
        if is_wikimedia(config.api_url) and config.downloads > 2:
            raise UsageError("--downloads must be 1 or 2 on Wikimedia hosts (their policy)")
        require_contact(config.api_url, config.contact)
        hosts.append(config.api_url)
    reach.require(hosts, user_agent=user_agent(config.contact), timeout=config.timeout)


def _check_paths(photos: pd.DataFrame, sets: dict[str, pd.DataFrame], out: Path) -> None:
    """Every path the release names lands inside ``out/data``: checked before anything is
    written (a release is someone else's file)."""
    named = [p for c in ("path", "mirror_of") if c in photos for p in photos[c].dropna()]
    named += [p for df in sets.values() for c in ("path_a", "path_b") if c in df for p in df[c]]
    for path in dict.fromkeys(map(str, named)):
        parse_manifest_path(path)  # a known root, a scene folder name, then a file
        paths.inside(out / "data", path, where="the release's photo")


def run(config: HydrateConfig, out: Path) -> registry.Made:
    """Fetch, check and lay out every photo of the release; returns ``out``."""
    photos, sets, card = _release(config.release)
    _check_paths(photos, sets, out)
    _check(config, photos)
    threshold = int(card.get("parameters", {}).get("phash_threshold", DEFAULT_THRESHOLD))
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, Any]] = {}
    originals = photos[photos["source"] != "mirror"]
    commons_rows = originals[originals["source"] == "commons"]
    if len(commons_rows):
        api = connect(config.api_url, politeness_of(config))
        results |= fetchers.commons(config, api, commons_rows, out, threshold)
    else:
        api = None
    others = originals[originals["source"] != "commons"]
    results |= fetchers.others(config, others, out, threshold)
    results |= fetchers.mirrors(photos[photos["source"] == "mirror"], results, out, threshold)
    report = _report(photos, sets, results, api)
    write_json(out / REPORT, report)
    _say(report)
    bad = {p for p, r in results.items() if r["status"] in ("missing", "refused")}
    if bad and not config.drop_missing:
        raise Incomplete(
            f"{report['counts']['missing']} photos missing, {report['counts']['refused']} "
            f"refused ({out / REPORT}); pass --drop-missing to write the manifests without "
            "their pairs"
        )
    _write(config, out, photos, sets, card, bad, report)
    return registry.Made(out, report["counts"])


def _report(
    photos: pd.DataFrame,
    sets: dict[str, pd.DataFrame],
    results: dict[str, dict[str, Any]],
    api: MediaWikiAPI | None,
) -> dict[str, Any]:
    """Counts, and each photo that is not there with the pairs that need it."""
    counts = {k: 0 for k in ("fetched", "older", "missing", "refused")}
    for r in results.values():
        counts[r["status"]] += 1
    titles = photos.set_index("path")["title"].to_dict()
    problems = []
    for path, r in sorted(results.items()):
        if r["status"] in ("missing", "refused"):
            pairs = {
                s: df.loc[(df["path_a"] == path) | (df["path_b"] == path), "pair_id"].tolist()
                for s, df in sets.items()
            }
            problems.append(
                {
                    "path": path,
                    "title": titles.get(path),
                    **r,
                    "pairs": {k: v for k, v in pairs.items() if v},
                }
            )
    older = sorted(p for p, r in results.items() if r["status"] == "older")
    return {
        "counts": counts,
        "api_requests": api.requests if api is not None else 0,
        "older_versions": older,
        "problems": problems,
    }


def _say(report: dict[str, Any]) -> None:
    c = report["counts"]
    log.info(
        "hydrated: %s fetched, %s at an older version (re-uploaded since), %s missing, "
        "%s refused; %s API requests",
        f"{c['fetched']:,}",
        f"{c['older']:,}",
        f"{c['missing']:,}",
        f"{c['refused']:,}",
        f"{report['api_requests']:,}",
    )
    for p in report["problems"][:10]:
        n = sum(len(v) for v in p["pairs"].values())
        log.warning(
            "%s %s (%s): %s; %d pairs need it",
            p["status"],
            p["path"],
            p["title"],
            p.get("reason"),
            n,
        )


def _write(
    config: HydrateConfig,
    out: Path,
    photos: pd.DataFrame,
    sets: dict[str, pd.DataFrame],
    card: dict[str, Any],
    bad: set[str],
    report: dict[str, Any],
) -> None:
    """The manifest folder: sets (without the pairs of ``bad`` photos), scenes' images
    tables from the credits, the card with the hydration and what was dropped, Croissant."""
    dropped: dict[str, int] = {}
    kept: dict[str, pd.DataFrame] = {}
    for name, df in sets.items():
        gone = df["path_a"].isin(bad) | df["path_b"].isin(bad)
        dropped[name] = int(gone.sum())
        kept[name] = df[~gone]
    _scene_tables(config.release, out, photos, bad)
    card = dict(card)
    card["hydration"] = {
        "release": str(config.release),
        "when": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "counts": report["counts"],
        "older_versions": report["older_versions"],
        "dropped": {"photos": sorted(bad), "pairs": dropped} if bad else None,
        "version": __version__,
    }
    rewrite_sets(out, kept, card)  # the card's counts are of what is there
    if bad:
        log.warning(
            "dropped %s pairs of %d photos that are not there: %s",
            f"{sum(dropped.values()):,}",
            len(bad),
            ", ".join(f"{k} {v:,}" for k, v in dropped.items() if v),
        )


def _scene_tables(release: Path, out: Path, photos: pd.DataFrame, bad: set[str]) -> None:
    """Each scene's images.parquet (and flip/images.parquet for mirrors), from the release's
    photos and credits: what credits, export and report read of a scene."""
    credits = pd.read_csv(release / "credits.csv", keep_default_na=False).set_index("path")
    rows: dict[tuple[str, str, bool], list[dict[str, Any]]] = {}
    for record in photos.to_dict("records"):
        p: dict[str, Any] = {
            k: None if not isinstance(v, str) and pd.isna(v) else v for k, v in record.items()
        }
        if p["path"] in bad:
            continue
        root, scene, local = parse_manifest_path(str(p["path"]))
        credit = credits.loc[p["path"]] if p["path"] in credits.index else {}
        row: dict[str, Any] = {name: None for name in schemas.IMAGES.names}
        row.update(
            scene=scene,
            image_id=p["image_id"],
            page_id=p["page_id"],
            title=p["title"],
            sha1=p["sha1"],
            width=p["width"],
            height=p["height"],
            local_path=local,
            local_width=p["width"],
            local_height=p["height"],
            description_url=p["description_url"],
            license=credit.get("license") or None,
            license_url=credit.get("license_url") or None,
            artist=credit.get("author") or None,
            status="ok",
            timestamp=p["timestamp"],
            direction_rule="hydrated from an ids release",
        )
        rows.setdefault((root, scene, p["source"] == "mirror"), []).append(row)
    for (root, scene, mirror), items in rows.items():
        folder = out / "data" / root / scene
        target = folder / "flip" / "images.parquet" if mirror else folder / "images.parquet"
        write_table(pa.Table.from_pylist(items, schema=schemas.IMAGES), target)
