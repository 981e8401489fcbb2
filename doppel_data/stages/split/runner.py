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
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc

from doppel_data import registry
from doppel_data.config import fingerprint
from doppel_data.errors import UsageError
from doppel_data.images import hash_cache
from doppel_data.labels.landmarks import landmarks_path, read_landmarks
from doppel_data.progress import progress_bar
from doppel_data.publish import licenses
from doppel_data.publish.licenses import allowed_families
from doppel_data.publish.manifest import SETS, TEST, TRAIN, TRAIN_FLIP, TRAIN_MEGADEPTH
from doppel_data.sampling import sample_table, scene_rng
from doppel_data.scene import schemas
from doppel_data.scene.files import write_bytes_atomic, write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.split import leakage, photo_hashes, rows
from doppel_data.stages.split.card import write_card
from doppel_data.stages.split.config import SplitConfig
from doppel_data.version import __version__

log = logging.getLogger(__name__)

WORKERS = min(8, 2 * (os.cpu_count() or 1))  # threads reading scenes: two a core hide reads
FLAGGED_LINES = 20  # more scenes flagged than this: one summary line in the log
ROOT = "data"
LANDMARKS = "landmarks.csv"


def scene_folders(
    root: Path, config: SplitConfig, made_by: tuple[str, ...] = registry.PAIR_MAKERS
) -> list[Scene]:
    """The scenes with pairs whose stage (one of ``made_by``) finished on the files now
    there (see :func:`doppel_data.registry.require`); an unfinished one is refused, or left
    out with ``--skip-unfinished``."""
    if not root.is_dir():
        raise UsageError(f"{root} is not a folder of scene folders")
    out = []
    for scene in sorted((Scene(p) for p in root.iterdir() if p.is_dir()), key=lambda s: s.name):
        if not scene.pairs.is_file():
            continue
        try:
            registry.require_pairs(scene, made_by)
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


@dataclass(frozen=True)
class SceneIn:
    """A scene split reads: its folder, the set family it feeds, and its dataset root."""

    scene: Scene
    split: str  # train, test (a landmark's split), or megadepth
    root: str  # scenes or megadepth: where its images are under the manifest's data/


@dataclass(frozen=True)
class Candidates:
    """A scene's pairs a set may take: the flagged and the refused images left out, once."""

    source: SceneIn
    images: pa.Table  # rows.read_images
    natural: pa.Table
    flips: pa.Table | None  # mirrored pairs (flip), training scenes only
    flagged: Flagged | None  # what the mislabel filter took away, when it flagged any


@dataclass
class Flagged:
    """Why a scene gave fewer pairs than it had: the images the mislabel filter flagged."""

    scene: str
    images: int  # flagged
    judged: int
    rule: str
    pairs_left_out: int  # candidates that touch a flagged image
    pairs_kept: int = 0  # rows the scene gave the sets

    def line(self) -> str:
        return (
            f"{self.scene}: {self.images}/{self.judged} images flagged by the filter "
            f"({self.rule} rule): {self.pairs_left_out:,} pairs left out, {self.pairs_kept:,} "
            "in the sets (see the report's flagged images, or --include-suspicious)"
        )


def gather(config: SplitConfig, rows: list[dict[str, str]]) -> list[SceneIn]:
    """Every scene split reads, in order: the finished scenes of --scenes, each named in the
    landmark list, then MegaDepth's (none a test landmark)."""
    landmarks = {r["scene"]: r["split"] for r in rows}
    scenes = scene_folders(config.scenes, config)
    if not scenes:
        raise UsageError(f"--scenes {config.scenes}: no scene folder with pairs.parquet")
    unknown = [s.name for s in scenes if s.name not in landmarks]
    if unknown:
        raise UsageError(
            f"scene {unknown[0]} is not in {config.landmarks}: add it as train or test"
        )
    listed_md = [s.name for s in scenes if landmarks[s.name] == "megadepth"]
    if listed_md:
        raise UsageError(
            f"scene {listed_md[0]} is listed as megadepth in {config.landmarks}: its pairs come "
            "from megadepth --megascenes, into the --megadepth folder"
        )
    out = [SceneIn(s, landmarks[s.name], "scenes") for s in scenes]
    if config.megadepth is None:
        return out
    test = leakage.TestLandmarks.of(rows, [s for s in scenes if landmarks[s.name] == "test"])
    for scene in scene_folders(config.megadepth, config, ("megadepth",)):
        if landmarks.get(scene.name) == "test":
            raise UsageError(
                f"MegaDepth scene {scene.name} is a test landmark in "
                f"{config.landmarks}: exclude it (megadepth --exclude)"
            )
        test.refuse(scene, config.landmarks)
        out.append(SceneIn(scene, "megadepth", "megadepth"))
    return out


def candidates(source: SceneIn, config: SplitConfig, licensed: Licensed) -> Candidates:
    """A scene's images and the natural (and mirrored) pairs its sets may take."""
    scene = source.scene
    images = rows.read_images(scene)
    verdicts = scene.verdicts()
    flagged = set() if config.include_suspicious else set(verdicts.flagged)
    refused = licensed.refusals(scene, images, source.root)

    def read(path: Path) -> tuple[pa.Table, int]:
        return rows.candidates(
            scene, path, unverified=config.include_unverified, flagged=flagged, refused=refused
        )

    natural, lost = read(scene.pairs)
    flips = None
    if source.split == "train" and scene.flip_pairs.is_file():
        flips, lost_flips = read(scene.flip_pairs)
        lost += lost_flips
    report = None
    if flagged:
        report = Flagged(scene.name, len(flagged), verdicts.judged, verdicts.rule, lost)
    return Candidates(source, images, natural, flips, report)


def sample(c: Candidates, config: SplitConfig) -> dict[str, pa.Table]:
    """The pairs each set draws from a scene, with the paper's caps and balance; each scene
    draws from its own generator, so the result does not depend on the order of scenes."""
    name, split = c.source.scene.name, c.source.split
    if split == "megadepth":
        rng = scene_rng(config.seed, "megadepth/" + name)
        md = rows.balanced(c.natural, config.max_megadepth_pairs, rng, strict=False, presorted=True)
        return {TRAIN_MEGADEPTH: md}
    rng = scene_rng(config.seed, name)
    if split == "test":
        return {
            TEST: rows.balanced(c.natural, config.max_test_pairs, rng, strict=True, presorted=True)
        }
    out = {}
    if rows.has_negatives(c.natural):
        out[TRAIN] = rows.balanced(c.natural, config.max_pairs, rng, strict=False, presorted=True)
    if c.flips is not None:
        flips = sample_table(c.flips, min(len(c.flips), config.max_pairs // 2), rng, presorted=True)
        sources = rows.flip_sources(flips, c.natural)
        out[TRAIN_FLIP] = pa.concat_tables([flips, sources], promote_options="permissive")
    return out


def scene_rows(
    source: SceneIn, config: SplitConfig, licensed: Licensed
) -> tuple[dict[str, pa.Table], Flagged | None, pa.Table]:
    """One scene, read, sampled and made into manifest rows (set -> rows), what the
    filter took away from it, and the dHashes its images.parquet kept (by manifest path)."""
    c = candidates(source, config, licensed)
    split = "test" if source.split == "test" else "train"
    where = (source.scene, source.root)
    out = {
        set_name: rows.manifest_rows(pairs, c.images, where, set_name, split)
        for set_name, pairs in sample(c, config).items()
    }
    if c.flagged is not None:
        c.flagged.pairs_kept = sum(len(t) for t in out.values())
    hashes = photo_hashes.written(
        c.images, source.scene.root, f"{source.root}/{source.scene.name}/"
    )
    return out, c.flagged, hashes


def read_scenes(
    sources: list[SceneIn], config: SplitConfig, licensed: Licensed
) -> tuple[dict[str, list[pa.Table]], list[Flagged], pa.Table]:
    """Every set's rows, scene by scene, the scenes the filter took pairs from, and the
    dHashes the scenes kept. Scenes are read in threads (parquet and arrow's kernels run
    without the GIL); results come back in scene order."""
    sets: dict[str, list[pa.Table]] = {s: [] for s in SETS}
    flagged, known = [], []
    with (
        progress_bar("reading scenes", total=len(sources), unit="scenes") as advance,
        ThreadPoolExecutor(WORKERS) as pool,
    ):
        for out, report, hashes in pool.map(lambda s: scene_rows(s, config, licensed), sources):
            for set_name, table in out.items():
                sets[set_name].append(table)
            if report is not None:
                flagged.append(report)
            known.append(hashes)
            advance(1)
    say_flagged(flagged)
    return sets, flagged, pa.concat_tables(known) if known else photo_hashes.NONE.empty_table()


def say_flagged(flagged: list[Flagged]) -> None:
    """A line a scene the filter took pairs from, or one line in all when there are more
    than ``FLAGGED_LINES`` (a thousand-scene split would print a thousand): the card has
    every scene's. A scene left with no pair is always named, as a warning."""
    emptied = [r for r in flagged if r.pairs_kept == 0]
    for report in emptied:
        log.warning("%s", report.line())
    rest = [r for r in flagged if r.pairs_kept > 0]
    if len(rest) <= FLAGGED_LINES:
        for report in rest:
            log.info("%s", report.line())
        return
    log.info(
        "%s scenes: %s images flagged by the filter, %s pairs left out, %s in the sets "
        "(card.json's \"flagged\" has each scene; see the report's flagged images, or "
        "--include-suspicious)",
        f"{len(rest):,}",
        f"{sum(r.images for r in rest):,}",
        f"{sum(r.pairs_left_out for r in rest):,}",
        f"{sum(r.pairs_kept for r in rest):,}",
    )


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


def run(config: SplitConfig, out_dir: Path) -> registry.Made:
    """Write the manifests; refuse (exit 2) on leakage. Returns ``out_dir``."""
    licensed = Licensed(config)  # an unknown --licenses entry is refused before any work
    config = dataclasses.replace(config, landmarks=landmarks_path(config.landmarks))
    sources = gather(config, read_landmarks(config.landmarks))
    frames, flagged, known = read_scenes(sources, config, licensed)
    frames[TEST] = cap_test(frames[TEST], config)
    tables = {s: _table(f) for s, f in frames.items()}
    roots = {"scenes": config.scenes, "megadepth": config.megadepth}
    cache = config.hash_cache or hash_cache.default_folder()
    leakage.check(tables, config, roots, cache, known)
    registry.discard_swap(out_dir)  # an older takedown's staged files never land over these
    write(out_dir, tables, config, licensed, flagged)
    return registry.Made(out_dir, settings=fingerprint(config))  # with the list it read


def write(
    out_dir: Path,
    tables: dict[str, pa.Table],
    config: SplitConfig,
    licensed: Licensed,
    flagged: list[Flagged],
) -> None:
    """The manifests, the dataset root's links, the landmark list it read and the card."""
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
    filtered = {
        f.scene: {k: v for k, v in dataclasses.asdict(f).items() if k != "scene"} for f in flagged
    }
    write_card(out_dir, tables, config, __version__, lic, filtered)


def _link_roots(config: SplitConfig, out_dir: Path) -> None:
    root = out_dir / ROOT
    root.mkdir(exist_ok=True)
    for name, target in (("scenes", config.scenes), ("megadepth", config.megadepth)):
        link = root / name
        if link.is_symlink() or link.exists():
            link.unlink()
        if target is not None:
            link.symlink_to(os.path.relpath(target.resolve(), root.resolve()))
