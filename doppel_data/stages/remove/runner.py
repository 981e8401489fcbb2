"""``doppel-data remove M --titles FILE``: a takedown. The photos named, and every pair that
uses one of them (a mirror of one included), leave every set of the manifest folder.

A test scene must stay balanced, so where the removal leaves a scene with more pairs of one
label, the surplus of that label (the last by pair id) goes too, and is recorded as such.
card.json gets a ``removals`` entry (when, which photos, how many pairs from each set) and
the ``removed_images`` that ``validate`` checks are never back; ``croissant.json`` is written
again over the new files. Exports made afterwards are made from the new sets.
"""

from __future__ import annotations

import datetime
import json
import logging
from pathlib import Path
from typing import Any

import pandas as pd

from doppel_data import registry
from doppel_data.errors import UsageError
from doppel_data.publish.manifest import TEST, read_sets, rewrite_sets
from doppel_data.scene.files import read_columns
from doppel_data.scene.folder import parse_manifest_path, source_id
from doppel_data.stages.remove.config import RemoveConfig
from doppel_data.version import __version__

log = logging.getLogger(__name__)

ID_PREFIXES = ("commons:", "megascenes:", "folder:", "synth:", "megadepth:")


def read_titles(path: Path) -> tuple[set[str], set[str]]:
    """(titles, image ids) named in the file: a Commons title in the form the wiki gives it
    (``File:Name with spaces.jpg``), also as written, for local sources' titles."""
    if not path.is_file():
        raise UsageError(f"--titles {path}: no such file")
    titles, ids = set(), set()
    for line in path.read_text(encoding="utf-8").splitlines():
        item = line.split("#", 1)[0].strip()
        if not item:
            continue
        if item.startswith(ID_PREFIXES):
            ids.add(source_id(item))
            continue
        name = item[5:] if item.lower().startswith("file:") else item
        # Commons writes "File:A b.jpg"; a local source's title is matched as it is written
        titles |= {"File:" + name.replace("_", " ").strip(), item, item.replace("_", " ")}
    if not titles and not ids:
        raise UsageError(f"--titles {path}: names no photo")
    return titles, ids


def _ids_of_titles(manifest: Path, sets: dict[str, pd.DataFrame], titles: set[str]) -> set[str]:
    """The image ids of the titles, from the images.parquet of every scene the sets use."""
    scenes = {
        parse_manifest_path(p)[:2] for df in sets.values() for p in df["path_a"].drop_duplicates()
    }
    found: set[str] = set()
    for root, scene in sorted(scenes):
        images = manifest / "data" / root / scene / "images.parquet"
        if titles and images.is_file():
            rows = read_columns(images, ["image_id", "title"])
            found |= set(rows.loc[rows["title"].isin(titles), "image_id"])
    return found


def _balanced(df: pd.DataFrame) -> tuple[pd.DataFrame, int]:
    """A test set with each scene's labels balanced again; and how many pairs that took."""
    keep = []
    for _, scene in df.groupby("scene", sort=False):
        n = int(min((scene["label"] == 1).sum(), (scene["label"] == 0).sum()))
        for label in (0, 1):
            rows = scene[scene["label"] == label].sort_values("pair_id")
            keep.append(rows.head(n))
    out = pd.concat(keep).sort_index() if keep else df.head(0)
    return out, len(df) - len(out)


def run(config: RemoveConfig) -> registry.Made:
    """Remove the photos and their pairs; returns the manifest folder (which the registry
    holds locked for the run)."""
    titles, ids = read_titles(config.titles)
    manifest = config.manifest_dir
    if registry.finish_swap(manifest):  # a killed run's rewrite, decided: carried out first
        log.info("finished the rewrite a killed run had begun in %s", manifest)
    sets = read_sets(manifest)
    removed = ids | _ids_of_titles(manifest, sets, titles)
    requested = {ln.split("#", 1)[0].strip() for ln in config.titles.read_text().splitlines()}
    requested -= {""}
    if _done_before(manifest, sets, removed, requested):
        log.info("%s: already taken down in %s; nothing left to remove", config.titles, manifest)
        return registry.Made(manifest, {"photos": 0, "pairs": {}, "already_removed": True})
    if not removed:
        raise UsageError(f"{config.titles}: none of its photos is in {manifest}")
    pairs: dict[str, int] = {}
    balancing: dict[str, int] = {}
    for name, df in sets.items():
        uses = df["image_a"].map(source_id).isin(removed)
        uses |= df["image_b"].map(source_id).isin(removed)
        kept = df[~uses]
        pairs[name] = int(uses.sum())
        if name == TEST:
            kept, balancing[name] = _balanced(kept)
        sets[name] = kept
    _record(manifest, config, removed, requested, pairs, balancing, sets)
    total = sum(pairs.values()) + sum(balancing.values())
    log.info(
        "removed %d photos: %s pairs (%s), %d more to keep test balanced",
        len(removed),
        f"{sum(pairs.values()):,}",
        ", ".join(f"{k} {v:,}" for k, v in pairs.items()),
        sum(balancing.values()),
    )
    log.info("%s pairs left the sets in all", f"{total:,}")
    return registry.Made(manifest, {"photos": len(removed), "pairs": pairs})


def _done_before(
    manifest: Path, sets: dict[str, pd.DataFrame], removed: set[str], requested: set[str]
) -> bool:
    """Whether this very takedown is already in place: no pair of the sets uses its photos,
    and the card records them removed (their ids, or every line of the request)."""
    for df in sets.values():
        if (
            df["image_a"].map(source_id).isin(removed) | df["image_b"].map(source_id).isin(removed)
        ).any():
            return False
    card = json.loads((manifest / "card.json").read_text())
    if removed:
        return removed <= set(card.get("removed_images", []))
    asked = {r for entry in card.get("removals", []) for r in entry.get("requested", [])}
    return bool(requested) and requested <= asked


def _record(
    manifest: Path,
    config: RemoveConfig,
    removed: set[str],
    requested: set[str],
    pairs: dict[str, int],
    balancing: dict[str, int],
    sets: dict[str, pd.DataFrame],
) -> None:
    """The new sets, with card.json's record of the removal (and croissant.json)."""
    path = manifest / "card.json"
    card: dict[str, Any] = json.loads(path.read_text())
    entry = {
        "when": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "requested": sorted(requested),
        "image_ids": sorted(removed),
        "pairs_removed": pairs,
        "pairs_removed_to_balance": balancing,
        "note": config.note,
        "version": __version__,
    }
    card.setdefault("removals", []).append(entry)
    card["removed_images"] = sorted(set(card.get("removed_images", [])) | removed)
    rewrite_sets(manifest, sets, card, into=registry.staging(manifest))
    registry.swap_in(manifest)  # every set changes, or none
