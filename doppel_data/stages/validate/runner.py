"""``doppel-data validate``: schema and invariants of a manifest folder, each problem named."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from doppel_data.errors import DoppelError, UsageError
from doppel_data.labels import decisions
from doppel_data.labels.directions import pair_label
from doppel_data.publish.manifest import SETS, TEST, TRAIN, TRAIN_FLIP, require_split
from doppel_data.scene import schemas
from doppel_data.scene.files import compatible
from doppel_data.scene.folder import Scene, parse_manifest_path, source_id
from doppel_data.stages.validate import export
from doppel_data.stages.validate.config import ValidateConfig

log = logging.getLogger(__name__)
MAX_LISTED = 20


class InvalidManifest(DoppelError):
    exit_code = 1


def problems(folder: Path) -> list[str]:
    """Every violated invariant, one line each (a folder split did not finish is refused)."""
    require_split(folder)
    found: list[str] = []
    tables: dict[str, pd.DataFrame] = {}
    for s in SETS:
        path = folder / f"{s}.parquet"
        if not path.is_file():
            found.append(f"{path.name}: missing")
            continue
        try:
            schema = pq.read_schema(path)
            table = pd.read_parquet(path)
        except (pa.ArrowException, OSError, ValueError) as e:
            found.append(f"{path.name}: not a readable parquet file ({e})")
            continue
        found += _schema_problems(path.name, schema)
        if all(
            f.name in schema.names and compatible(schema.field(f.name).type, f.type)
            for f in schemas.MANIFEST
        ):
            tables[s] = table  # the checks below can read its columns
    for s, df in tables.items():
        found += _set_problems(folder, s, df)
    found += _leakage(tables)
    found += _caps(folder, tables)
    found += _review_problems(folder, tables)
    found += _conflict_problems(folder, tables)
    found += _removed_problems(folder, tables)
    return found


def _conflict_problems(folder: Path, tables: dict[str, pd.DataFrame]) -> list[str]:
    """No pair uses an image whose category and geometry disagree, unless --on-conflict gave
    it a side or a review moved it to one."""
    out: list[str] = []
    for s, df in tables.items():
        natural = df[df["path_a"].str.startswith("scenes/") & (df["source"] == "natural")]
        for scene_name, rows in natural.groupby("scene"):
            scene = Scene(folder / "data" / "scenes" / str(scene_name))
            sources = scene.label_sources()
            open_ = sources.index[
                (sources["label_source"] == "conflict") & sources["direction"].isna()
            ]
            undecided = set(open_) - set(decisions.read(scene).moved)
            for r in rows.itertuples(index=False):
                if {source_id(r.image_a), source_id(r.image_b)} & undecided:
                    out.append(
                        f"{s}: pair {r.pair_id} uses an image whose category and "
                        "geometry disagree; settle it with doppel-data review, or make "
                        "the scene again with --on-conflict category|geometry"
                    )
    return out[:MAX_LISTED]


def _removed_problems(folder: Path, tables: dict[str, pd.DataFrame]) -> list[str]:
    """No photo a takedown removed (card.json's ``removed_images``) is back in a set."""
    card = folder / "card.json"
    try:
        removed = set(json.loads(card.read_text()).get("removed_images", []))
    except (OSError, ValueError):
        return []  # _caps names an unreadable card
    out = []
    for s, df in tables.items():
        for side in ("a", "b"):
            back = df.loc[df[f"image_{side}"].map(source_id).isin(removed), f"image_{side}"]
            out += [f"{s}: removed photo {i} is back (doppel-data remove)" for i in back.unique()]
    return out


def _schema_problems(name: str, schema: pa.Schema) -> list[str]:
    out = []
    for field in schemas.MANIFEST:
        if field.name not in schema.names:
            out.append(f"{name}: column {field.name} missing")
        elif not (got := schema.field(field.name).type).equals(field.type):
            out.append(f"{name}: column {field.name} is {got}, expected {field.type}")
    return out


def _path_problems(s: str, df: pd.DataFrame) -> list[str]:
    """Paths that would leave the dataset root (an exporter would write them anywhere)."""
    out = []
    for side in ("a", "b"):
        for p in df[f"path_{side}"].unique():
            try:
                parse_manifest_path(p)
            except UsageError as e:
                out.append(f"{s}: {e}")
    return out[:MAX_LISTED]


def _set_problems(folder: Path, s: str, df: pd.DataFrame) -> list[str]:
    out = []
    bad = ~df["label"].isin([0, 1])
    out += [
        f"{s}: pair {p} has label {v}"
        for p, v in zip(df.loc[bad, "pair_id"], df.loc[bad, "label"], strict=True)
    ]
    out += [f"{s}: pair {p} is listed twice" for p in df.loc[df["pair_id"].duplicated(), "pair_id"]]
    out += [
        f"{s}: pair {p} has set {v}"
        for p, v in zip(df["pair_id"], df["set"], strict=True)
        if v != s
    ]
    if s == TEST:
        unnatural = df[df["source"] != "natural"]
        pairs = zip(unnatural["pair_id"], unnatural["source"], strict=True)
        out += [f"test: pair {p} is a {v} pair (test is natural pairs only)" for p, v in pairs]
        counts = df.groupby(["scene", "label"]).size().unstack(fill_value=0)
        for scene, row in counts.iterrows():
            if row.get(0, 0) != row.get(1, 0):
                out.append(
                    f"test: scene {scene} has {row.get(1, 0)} positives and {row.get(0, 0)} "
                    "negatives (must be balanced)"
                )
    flips = df[df["source"] == "flip"]
    out += [f"{s}: flip pair {p} has label 1" for p in flips.loc[flips["label"] != 0, "pair_id"]]
    root = folder / "data"
    unsafe = _path_problems(s, df)
    if unsafe:
        return out + unsafe
    for side in ("a", "b"):
        missing = [p for p in df[f"path_{side}"].unique() if not (root / p).exists()]
        out += [f"{s}: image file missing: data/{p}" for p in missing[:MAX_LISTED]]
        if len(missing) > MAX_LISTED:
            out.append(f"{s}: ... and {len(missing) - MAX_LISTED} more missing images")
    return out


def _leakage(tables: dict[str, pd.DataFrame]) -> list[str]:
    if TEST not in tables:
        return []
    test = tables[TEST]
    train = pd.concat([df for s, df in tables.items() if s != TEST], ignore_index=True)
    out = [
        f"test scene {s} is in a training set"
        for s in sorted(set(test["scene"]) & set(train["scene"]))
    ]
    test_sha = set(test["sha1_a"]) | set(test["sha1_b"])
    train_sha = set(train["sha1_a"]) | set(train["sha1_b"])
    out += [
        f"image sha1 {h} is in test and in training"
        for h in sorted(test_sha & train_sha)[:MAX_LISTED]
    ]
    return out


def _caps(folder: Path, tables: dict[str, pd.DataFrame]) -> list[str]:
    card = folder / "card.json"
    if not card.is_file():
        return ["card.json: missing"]
    try:
        cap = int(json.loads(card.read_text())["parameters"]["max_pairs"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        return [f"card.json: unreadable or without parameters.max_pairs ({type(e).__name__}: {e})"]
    out = []
    for s in (TRAIN, TRAIN_FLIP):
        for scene, n in (
            tables.get(s, pd.DataFrame(columns=["scene"])).groupby("scene").size().items()
        ):
            if n > cap:
                out.append(f"{s}: scene {scene} has {n} pairs, over the cap of {cap}")
    return out


def _review_problems(folder: Path, tables: dict[str, pd.DataFrame]) -> list[str]:
    """The manifests agree with each scene's review.parquet: nothing dropped is in a set, and
    pairs of moved images (or judged wrong) carry the label the review gives them."""
    out: list[str] = []
    for s, df in tables.items():
        for scene_name, rows in df[df["path_a"].str.startswith("scenes/")].groupby("scene"):
            scene = Scene(folder / "data" / "scenes" / str(scene_name))
            if scene.review.is_file():
                out += _scene_review_problems(s, scene, rows)
    extra = (
        [f"... and {len(out) - MAX_LISTED} more review problems"] if len(out) > MAX_LISTED else []
    )
    return out[:MAX_LISTED] + extra


def _scene_review_problems(s: str, scene: Scene, rows: pd.DataFrame) -> list[str]:
    review = decisions.read(scene)
    images = decisions.apply_images(scene.read_images(), review)
    direction = images.set_index("image_id")["direction"]
    out = []
    for r in rows.itertuples(index=False):
        a, b = source_id(r.image_a), source_id(r.image_b)
        if {a, b} & review.dropped_images:
            out.append(f"{s}: pair {r.pair_id} has an image review dropped")
        elif (a, b) in review.dropped_pairs:
            out.append(f"{s}: pair {r.pair_id} was dropped by review")
        elif r.source == "natural" and (
            {a, b} & review.moved.keys() or (a, b) in review.wrong_pairs
        ):
            want = pair_label(direction.get(a), direction.get(b))
            if want is not None and (a, b) in review.wrong_pairs:
                want = 1 - want
            if want != r.label:
                out.append(
                    f"{s}: pair {r.pair_id} has label {r.label}; review says {want}: "
                    "run mine-pairs and split again"
                )
    return out


def run(config: ValidateConfig) -> Path:
    """Raise (exit 1) listing every problem; returns the folder when it is valid."""
    checked = []
    if config.manifest_dir is not None:
        checked.append((config.manifest_dir, problems, "run `doppel-data split` first"))
    if config.export is not None:
        checked.append((config.export, export.problems, "run `doppel-data export` first"))
    for folder, find, hint in checked:
        if not folder.is_dir():
            raise UsageError(f"{folder} is not a folder; {hint}")
        found = find(folder)
        if found:
            raise InvalidManifest(f"{len(found)} problems in {folder}:\n" + "\n".join(found))
        log.info("%s is valid", folder)
    return checked[-1][0]
