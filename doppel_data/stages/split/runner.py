"""Stage 4, ``doppel-data split``: mined scenes -> train and test manifests, no leakage.

Writes ``MANIFEST_DIR/{train,train_flip,train_megadepth,test}.parquet``, ``card.json`` and a
``README.md`` dataset card, and ``landmarks.csv``, the list it read. Image paths are relative
to the dataset root ``MANIFEST_DIR/data``, which holds relative links ``scenes`` and
``megadepth`` to the input folders, so a manifest folder moved together with its inputs
still resolves.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import threading
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc

from doppel_data import __version__, registry
from doppel_data.errors import UsageError
from doppel_data.labels.landmarks import landmarks_path, read_landmarks
from doppel_data.progress import progress_bar
from doppel_data.publish import licenses
from doppel_data.publish.licenses import allowed_families
from doppel_data.publish.manifest import SETS, TEST, TRAIN, TRAIN_FLIP, TRAIN_MEGADEPTH
from doppel_data.sampling import sample_table, scene_rng
from doppel_data.scene import markers, schemas
from doppel_data.scene.files import write_bytes_atomic, write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.split import leakage, rows
from doppel_data.stages.split.card import write_card
from doppel_data.stages.split.config import SplitConfig

log = logging.getLogger(__name__)

WORKERS = min(4, os.cpu_count() or 1)  # threads reading scenes
ROOT = "data"
LANDMARKS = "landmarks.csv"


def scene_folders(
    root: Path, config: SplitConfig, made_by: tuple[str, ...] = ("mine-pairs", "adopt")
) -> list[Scene]:
    """The scenes with pairs whose stages (one of ``made_by``) finished on the files now
    there (see :func:`doppel_data.registry.require`); an unfinished one is refused, or left
    out with ``--skip-unfinished``."""
    if not root.is_dir():
        raise UsageError(f"{root} is not a folder of scene folders")
    out = []
    for scene in sorted((Scene(p) for p in root.iterdir() if p.is_dir()), key=lambda s: s.name):
        if not scene.pairs.is_file():
            continue
        try:
            # the first of the stages that make pairs whose marker is here (or the first)
            made = next((m for m in made_by if markers.read(scene.root, m)), made_by[0])
            registry.require(made, scene)
            if scene.flip_pairs.is_file():
                registry.require("flip", scene)
        except UsageError as e:
            if not config.skip_unfinished:
                raise UsageError(f"{e} (or pass --skip-unfinished)") from None
            log.warning("left out: %s", e)
            continue
        out.append(scene)
    return out


class Licensed:
    """The license rule (``--licenses``): which images may enter a set, scene by scene, and
    what was left out and why, for the card."""

    def __init__(self, config: SplitConfig) -> None:
        self.allowed = allowed_families(config.licenses)
        self.refused: Counter[str] = Counter()  # reason -> images left out
        self.names: dict[str, str] = {}  # "<root>/<scene>|<image id>" -> license
        self._lock = threading.Lock()  # scenes are read in threads

    def refusals(self, scene: Scene, images: pa.Table, root: str = "scenes") -> set[str]:
        """The ids of the scene's images (:func:`rows.read_images`) that may not be shared."""
        ok = pc.and_(pc.invert(images["mirror"]), pc.equal(images["status"], "ok"))
        cols = [c for c in ("image_id", "license", "artist") if c in images.column_names]
        # the first row of an id counts, as everywhere else
        table = {
            r["image_id"]: SimpleNamespace(**r)
            for r in reversed(images.filter(ok).select(cols).to_pylist())
        }
        refused = licenses.refusals(table.values(), self.allowed)
        key = f"{root}/{scene.name}|"
        names = {
            key + i: getattr(r, "license", None) or "license unknown" for i, r in table.items()
        }
        with self._lock:
            self.refused.update(refused.values())
            self.names.update(names)
        return set(refused)

    def counts(self, tables: dict[str, pa.Table]) -> dict[str, Any]:
        """Images of the sets by license, and the images the rule left out by reason."""
        keys: set[str] = set()
        for set_name, table in tables.items():
            root = "megadepth" if set_name == TRAIN_MEGADEPTH else "scenes"
            for side in ("a", "b"):
                ids = rows.source_ids(table[f"image_{side}"])
                key = pc.binary_join_element_wise(f"{root}/", table["scene"], "|", ids, "")
                keys.update(pc.unique(key).to_pylist())
        by_license = Counter(self.names.get(k, "license unknown") for k in keys)
        refused = sorted(self.refused.items(), key=lambda kv: (-kv[1], kv[0]))  # stable
        return {
            "allowed": sorted(self.allowed),
            "images_by_license": dict(sorted(by_license.items())),
            "refused": dict(refused),
        }


def _natural(
    scene: Scene, config: SplitConfig, licensed: Licensed, root: str
) -> tuple[pa.Table, pa.Table, tuple[set[str], set[str]]]:
    """A scene's images (:func:`rows.read_images`), the natural pairs a set may take, and
    the images they must not touch (flagged by the KNN filter, refused by their license)."""
    images = rows.read_images(scene)
    flagged = set() if config.include_suspicious else scene.flagged()
    left_out = (flagged, licensed.refusals(scene, images, root))
    return images, _candidates(scene, scene.pairs, config, left_out), left_out


def _candidates(
    scene: Scene, path: Path, config: SplitConfig, left_out: tuple[set[str], set[str]]
) -> pa.Table:
    flagged, refused = left_out
    return rows.candidates(
        scene, path, unverified=config.include_unverified, flagged=flagged, refused=refused
    )


def gather(
    config: SplitConfig, landmarks: dict[str, str], licensed: Licensed
) -> dict[str, list[pa.Table]]:
    """Every set's rows, scene by scene, with the paper's caps and balance."""
    sets: dict[str, list[pa.Table]] = {s: [] for s in SETS}
    scenes = scene_folders(config.scenes, config)
    if not scenes:
        raise UsageError(f"--scenes {config.scenes}: no scene folder with pairs.parquet")
    unknown = [s.name for s in scenes if s.name not in landmarks]
    if unknown:
        raise UsageError(
            f"scene {unknown[0]} is not in {config.landmarks}: add it as train or test"
        )

    def one(scene: Scene) -> list[tuple[str, pa.Table]]:
        return _scene_sets(scene, config, landmarks[scene.name], licensed)

    # scenes in threads: reading parquet and arrow's kernels run without the GIL; results
    # come back in scene order, each scene drawn from its own generator
    with (
        progress_bar("reading scenes", total=len(scenes), unit="scenes") as advance,
        ThreadPoolExecutor(WORKERS) as pool,
    ):
        for out in pool.map(one, scenes):
            for set_name, table in out:
                sets[set_name].append(table)
            advance(1)
    sets[TEST] = cap_test(sets[TEST], config)
    if config.megadepth is not None:
        sets[TRAIN_MEGADEPTH] = _megadepth(config, landmarks, licensed)
    return sets


def _scene_sets(
    scene: Scene, config: SplitConfig, split: str, licensed: Licensed
) -> list[tuple[str, pa.Table]]:
    """A Commons (or synth, folder) scene's rows: (set, rows) for each set it enters."""
    rng = scene_rng(config.seed, scene.name)
    images, natural, left_out = _natural(scene, config, licensed, "scenes")
    where = (scene, "scenes")
    if split == "test":
        test = rows.balanced(natural, config.max_test_pairs, rng, strict=True, presorted=True)
        return [(TEST, rows.manifest_rows(test, images, where, TEST, "test"))]
    out = []
    if rows.has_negatives(natural):
        train = rows.balanced(natural, config.max_pairs, rng, strict=False, presorted=True)
        out.append((TRAIN, rows.manifest_rows(train, images, where, TRAIN, "train")))
    if scene.flip_pairs.is_file():
        flips = _candidates(scene, scene.flip_pairs, config, left_out)
        flips = sample_table(flips, min(len(flips), config.max_pairs // 2), rng, presorted=True)
        both = pa.concat_tables(
            [flips, rows.flip_sources(flips, natural)], promote_options="permissive"
        )
        out.append((TRAIN_FLIP, rows.manifest_rows(both, images, where, TRAIN_FLIP, "train")))
    return out


def _megadepth(
    config: SplitConfig, landmarks: dict[str, str], licensed: Licensed
) -> list[pa.Table]:
    assert config.megadepth is not None
    out = []
    for scene in scene_folders(config.megadepth, config, ("megadepth",)):
        if landmarks.get(scene.name) == "test":
            raise UsageError(
                f"MegaDepth scene {scene.name} is a test landmark in "
                f"{config.landmarks}: exclude it (megadepth --exclude)"
            )
        rng = scene_rng(config.seed, "megadepth/" + scene.name)
        images, natural, _ = _natural(scene, config, licensed, "megadepth")
        md = rows.balanced(natural, config.max_megadepth_pairs, rng, strict=False, presorted=True)
        out.append(rows.manifest_rows(md, images, (scene, "megadepth"), TRAIN_MEGADEPTH, "train"))
    return out


def cap_test(frames: list[pa.Table], config: SplitConfig) -> list[pa.Table]:
    """At most ``--test-pairs`` test pairs: every scene keeps the same share of its balanced
    pairs (an even number, half of each label), so balance per scene holds."""
    total = sum(len(f) for f in frames)
    if config.test_pairs is None or total <= config.test_pairs:
        return frames
    share = config.test_pairs / total
    out = []
    for frame in (f for f in frames if len(f)):
        scene = frame["scene"][0].as_py()
        keep = int(len(frame) * share) // 2 * 2
        rng = scene_rng(config.seed, "test-cap/" + scene)
        out.append(rows.in_order(rows.balanced(frame, keep, rng, strict=True, presorted=False)))
    log.info(
        "test: kept %s/%s pairs (--test-pairs %s)",
        f"{sum(len(f) for f in out):,}",
        f"{total:,}",
        f"{config.test_pairs:,}",
    )
    return out


def _table(frames: list[pa.Table]) -> pa.Table:
    """A set's rows in one table, by scene and pair id (the order does not depend on the
    order scenes were read in). Each frame is one scene's, already in order."""
    if not frames:
        return schemas.MANIFEST.empty_table()
    frames = sorted((f for f in frames if len(f)), key=lambda f: f["scene"][0].as_py())
    scenes = [pc.unique(f["scene"]).to_pylist() for f in frames]
    if all(len(s) == 1 for s in scenes) and len({s[0] for s in scenes}) == len(scenes):
        return pa.concat_tables(frames) if frames else schemas.MANIFEST.empty_table()
    return rows.in_order(pa.concat_tables(frames).combine_chunks())


def run(config: SplitConfig, out_dir: Path) -> Path:
    """Write the manifests; refuse (exit 2) on leakage. Returns ``out_dir``."""
    licensed = Licensed(config)  # an unknown --licenses entry is refused before any work
    config = dataclasses.replace(config, landmarks=landmarks_path(config.landmarks))
    landmarks = {r["scene"]: r["split"] for r in read_landmarks(config.landmarks)}
    tables = {s: _table(frames) for s, frames in gather(config, landmarks, licensed).items()}
    leakage.check(tables, config, {"scenes": config.scenes, "megadepth": config.megadepth})
    out_dir.mkdir(parents=True, exist_ok=True)
    _link_roots(config, out_dir)
    with ThreadPoolExecutor(len(tables)) as pool:  # arrow writes without the GIL
        list(pool.map(lambda s: write_table(tables[s], out_dir / f"{s}.parquet"), tables))
    for s, table in tables.items():
        log.info(
            "%s: %s pairs over %d scenes", s, f"{len(table):,}", len(pc.unique(table["scene"]))
        )
    # the list it read, beside the manifests: scene -> split and paper name, for the report
    write_bytes_atomic(out_dir / LANDMARKS, landmarks_path(config.landmarks).read_bytes())
    lic = licensed.counts(tables)
    if lic["refused"]:
        log.info(
            "left out by --licenses: %s", ", ".join(f"{k} {v:,}" for k, v in lic["refused"].items())
        )
    write_card(out_dir, tables, config, __version__, lic)
    registry.complete("split", config, out_dir)
    return out_dir


def _link_roots(config: SplitConfig, out_dir: Path) -> None:
    root = out_dir / ROOT
    root.mkdir(exist_ok=True)
    for name, target in (("scenes", config.scenes), ("megadepth", config.megadepth)):
        link = root / name
        if link.is_symlink() or link.exists():
            link.unlink()
        if target is not None:
            link.symlink_to(os.path.relpath(target.resolve(), root.resolve()))
