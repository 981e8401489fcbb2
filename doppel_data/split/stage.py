"""Stage 4, ``doppel-data split``: mined scenes -> train and test manifests, no leakage.

Writes ``MANIFEST_DIR/{train,train_flip,train_megadepth,test}.parquet``, ``card.json`` and a
``README.md`` dataset card, and ``landmarks.csv``, the list it read. Image paths are relative
to the dataset root ``MANIFEST_DIR/data``, which holds relative links ``scenes`` and
``megadepth`` to the input folders, so a manifest folder moved together with its inputs
still resolves.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from doppel_data import __version__, licenses, markers, schemas, stages
from doppel_data.config import fingerprint
from doppel_data.errors import UsageError
from doppel_data.landmarks import landmarks_path, read_landmarks
from doppel_data.licenses import allowed_families
from doppel_data.parquet_io import read_columns, write_bytes_atomic, write_table
from doppel_data.sampling import sample, scene_rng
from doppel_data.scene import Scene, manifest_path, source_id
from doppel_data.split import leakage
from doppel_data.split.card import write_card
from doppel_data.split.config import SplitConfig

log = logging.getLogger(__name__)

SETS = ("train", "train_flip", "train_megadepth", "test")
ROOT = "data"
LANDMARKS = "landmarks.csv"


def _keep(pairs: pd.DataFrame, config: SplitConfig) -> pd.DataFrame:
    # columns no set holds go first: each filter and sample below copies every column
    pairs = pairs.drop(columns=["config", "direction_a", "direction_b"], errors="ignore")
    ok = pairs["label"].notna()
    if not config.include_unverified:
        ok &= pairs["verified"]
    if not config.include_suspicious:
        ok &= ~pairs["suspicious"]
    return pairs[ok]


def balanced(
    pairs: pd.DataFrame, cap: int | None, rng: np.random.Generator, strict: bool
) -> pd.DataFrame:
    """Half positives, half negatives up to ``cap``; ``strict`` drops the excess of the larger
    side (test), otherwise the larger side fills what the smaller can't (training)."""
    pos = pairs[pairs["label"] == 1]
    neg = pairs[pairs["label"] == 0]
    cap = cap if cap is not None else len(pairs)
    if strict:
        n_pos = n_neg = min(len(pos), len(neg), cap // 2)
    else:
        n_neg = min(len(neg), cap // 2)
        n_pos = min(len(pos), cap - n_neg)
        n_neg = min(len(neg), cap - n_pos)
    take = [sample(pos, n_pos, rng), sample(neg, n_neg, rng)]
    return pd.concat(take, ignore_index=True)


def scene_folders(
    root: Path, config: SplitConfig, made_by: tuple[str, ...] = ("mine-pairs", "adopt")
) -> list[Scene]:
    """The scenes with pairs whose stages (one of ``made_by``) finished on the files now
    there (see :func:`doppel_data.stages.require`); an unfinished one is refused, or left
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
            stages.require(made, scene)
            if scene.flip_pairs.is_file():
                stages.require("flip", scene)
        except UsageError as e:
            if not config.skip_unfinished:
                raise UsageError(f"{e} (or pass --skip-unfinished)") from None
            log.warning("left out: %s", e)
            continue
        out.append(scene)
    return out


def _images(scene: Scene) -> pd.DataFrame:
    images = scene.read_images(with_flips=True, columns=["image_id", "local_path", "sha1"])
    images = images.drop_duplicates("image_id")
    return images[["image_id", "local_path", "sha1"]].set_index("image_id")


def _rows(
    pairs: pd.DataFrame, scene: Scene, prefix: str, set_name: str, split: str
) -> pd.DataFrame:
    images = _images(scene)
    out = pairs.copy()
    for side in ("a", "b"):
        ids = out[f"image_{side}"]
        missing = ~ids.isin(images.index)
        if missing.any():
            raise UsageError(f"{scene.root}: image {ids[missing].iloc[0]} of a pair is not in "
                             "images.parquet; mine the scene again")  # fmt: skip
        out[f"path_{side}"] = manifest_path(prefix, scene.name, ids.map(images["local_path"]))
        out[f"sha1_{side}"] = ids.map(images["sha1"])
    out["source"] = out["source"].fillna("natural") if "source" in out else "natural"
    if "flipped" not in out:
        out["flipped"] = None
    out["set"], out["split"] = set_name, split
    key = out["scene"] + "|" + out["image_a"] + "|" + out["image_b"] + "|" + out["source"]
    # tolist: pandas 3's arrow-backed strings iterate element by element otherwise
    out["pair_id"] = [hashlib.sha1(k.encode()).hexdigest()[:16] for k in key.tolist()]
    return out[schemas.MANIFEST.names]


class Licensed:
    """The license rule (``--licenses``): which images may enter a set, scene by scene, and
    what was left out and why, for the card."""

    def __init__(self, config: SplitConfig) -> None:
        self.allowed = allowed_families(config.licenses)
        self.refused: Counter[str] = Counter()  # reason -> images left out
        self.names: dict[str, str] = {}  # "<root>/<scene>|<image id>" -> license
        self._out: dict[str, set[str]] = {}

    def keep(self, scene: Scene, pairs: pd.DataFrame, root: str = "scenes") -> pd.DataFrame:
        """The pairs whose two images (a mirror: its original) may be shared."""
        out = self._refused(scene, f"{root}/{scene.name}")
        if not out or pairs.empty:
            return pairs
        bad = pairs["image_a"].map(source_id).isin(out) | pairs["image_b"].map(source_id).isin(out)
        return pairs[~bad]

    def _refused(self, scene: Scene, key: str) -> set[str]:
        if key not in self._out:
            table = read_columns(scene.images, ["image_id", "status", "license", "artist"])
            table = table[table["status"] == "ok"].drop_duplicates("image_id")
            refused = licenses.refusals(table.itertuples(index=False), self.allowed)
            self.refused.update(refused.values())
            self.names.update(zip(key + "|" + table["image_id"], table["license"].fillna(
                "license unknown"), strict=True))  # fmt: skip
            self._out[key] = set(refused)
        return self._out[key]

    def counts(self, tables: dict[str, pd.DataFrame]) -> dict[str, Any]:
        """Images of the sets by license, and the images the rule left out by reason."""
        keys: set[str] = set()
        for set_name, df in tables.items():
            root = "megadepth" if set_name == "train_megadepth" else "scenes"
            for side in ("a", "b"):  # distinct (scene, image) first: a few per pair
                seen = df[["scene", f"image_{side}"]].drop_duplicates()
                pairs = zip(seen["scene"].tolist(), seen[f"image_{side}"].tolist(), strict=True)
                keys.update(f"{root}/{scene}|{source_id(image)}" for scene, image in pairs)
        by_license = Counter(self.names.get(k, "license unknown") for k in keys)
        return {"allowed": sorted(self.allowed),
                "images_by_license": dict(sorted(by_license.items())),
                "refused": dict(self.refused.most_common())}  # fmt: skip


def gather(
    config: SplitConfig, landmarks: dict[str, str], licensed: Licensed
) -> dict[str, list[pd.DataFrame]]:
    """Every set's rows, scene by scene, with the paper's caps and balance."""
    sets: dict[str, list[pd.DataFrame]] = {s: [] for s in SETS}
    scenes = scene_folders(config.scenes, config)
    if not scenes:
        raise UsageError(f"--scenes {config.scenes}: no scene folder with pairs.parquet")
    for scene in scenes:
        if scene.name not in landmarks:
            raise UsageError(f"scene {scene.name} is not in {config.landmarks}: add it as train "
                             "or test")  # fmt: skip
        rng = scene_rng(config.seed, scene.name)
        natural = licensed.keep(scene, _keep(scene.read_pairs(), config))
        if landmarks[scene.name] == "test":
            test = balanced(natural, config.max_test_pairs, rng, strict=True)
            sets["test"].append(_rows(test, scene, "scenes", "test", "test"))
            continue
        if (natural["label"] == 0).any():
            train = balanced(natural, config.max_pairs, rng, strict=False)
            sets["train"].append(_rows(train, scene, "scenes", "train", "train"))
        if scene.flip_pairs.is_file():
            flips = licensed.keep(scene, _keep(scene.read_flip_pairs(), config))
            flips = sample(flips, min(len(flips), config.max_pairs // 2), rng)
            sources = _flip_sources(flips, natural)
            rows = pd.concat([flips, sources], ignore_index=True)
            sets["train_flip"].append(_rows(rows, scene, "scenes", "train_flip", "train"))
    sets["test"] = cap_test(sets["test"], config)
    if config.megadepth is not None:
        for scene in scene_folders(config.megadepth, config, ("megadepth",)):
            if landmarks.get(scene.name) == "test":
                raise UsageError(
                    f"MegaDepth scene {scene.name} is a test landmark in "
                    f"{config.landmarks}: exclude it (megadepth --exclude)"
                )
            rng = scene_rng(config.seed, "megadepth/" + scene.name)
            md = balanced(licensed.keep(scene, _keep(scene.read_pairs(), config), "megadepth"),
                          config.max_megadepth_pairs, rng, strict=False)  # fmt: skip
            sets["train_megadepth"].append(_rows(md, scene, "megadepth", "train_megadepth",
                                                 "train"))  # fmt: skip
    return sets


def cap_test(frames: list[pd.DataFrame], config: SplitConfig) -> list[pd.DataFrame]:
    """At most ``--test-pairs`` test pairs: every scene keeps the same share of its balanced
    pairs (an even number, half of each label), so balance per scene holds."""
    total = sum(len(f) for f in frames)
    if config.test_pairs is None or total <= config.test_pairs:
        return frames
    share = config.test_pairs / total
    out = []
    for frame in (f for f in frames if len(f)):
        scene = frame["scene"].iloc[0]
        keep = int(len(frame) * share) // 2 * 2
        rng = scene_rng(config.seed, "test-cap/" + scene)
        out.append(balanced(frame, keep, rng, strict=True))
    log.info("test: kept %s/%s pairs (--test-pairs %s)", f"{sum(len(f) for f in out):,}",
             f"{total:,}", f"{config.test_pairs:,}")  # fmt: skip
    return out


def _flip_sources(flips: pd.DataFrame, natural: pd.DataFrame) -> pd.DataFrame:
    """The positive each mirrored pair was made from."""
    a, b = flips["image_a"].map(source_id), flips["image_b"].map(source_id)
    keys = pd.DataFrame({"image_a": a, "image_b": b}).drop_duplicates()
    return natural.merge(keys, on=["image_a", "image_b"])


def run(config: SplitConfig, out_dir: Path) -> Path:
    """Write the manifests; refuse (exit 2) on leakage. Returns ``out_dir``."""
    licensed = Licensed(config)  # an unknown --licenses entry is refused before any work
    config = dataclasses.replace(config, landmarks=landmarks_path(config.landmarks))
    landmarks = {r["scene"]: r["split"] for r in read_landmarks(config.landmarks)}
    sets = gather(config, landmarks, licensed)
    tables = {
        s: pd.concat(frames, ignore_index=True).sort_values(["scene", "pair_id"])
        if frames else pd.DataFrame(columns=schemas.MANIFEST.names)
        for s, frames in sets.items()
    }  # fmt: skip
    leakage.check(tables, config, {"scenes": config.scenes, "megadepth": config.megadepth})
    out_dir.mkdir(parents=True, exist_ok=True)
    _link_roots(config, out_dir)
    for s, df in tables.items():
        table = pa.Table.from_pandas(df.reset_index(drop=True), schema=schemas.MANIFEST,
                                     preserve_index=False)  # fmt: skip
        write_table(table, out_dir / f"{s}.parquet")
        log.info("%s: %s pairs over %d scenes", s, f"{len(df):,}", df["scene"].nunique())
    # the list it read, beside the manifests: scene -> split and paper name, for the report
    write_bytes_atomic(out_dir / LANDMARKS, landmarks_path(config.landmarks).read_bytes())
    lic = licensed.counts(tables)
    if lic["refused"]:
        log.info("left out by --licenses: %s", ", ".join(f"{k} {v:,}" for k, v in
                                                      lic["refused"].items()))  # fmt: skip
    write_card(out_dir, tables, config, __version__, lic)
    markers.write(out_dir, "split", settings=fingerprint(config), inputs={})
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
