"""Publishing: Croissant, Hugging Face and Doppelgangers++ exports read back by the real
readers (mlcroissant, datasets, huggingface_hub, the Doppelgangers++ loader's joins), their
checksums and credits checked by ``validate --export``, and bad input refused."""

from __future__ import annotations

import csv
import hashlib
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from doppel_data.errors import UsageError
from doppel_data.publish.manifest import SETS
from doppel_data.stages.export import runner as export
from tests.helpers import cli, run_stage, split_config

pytestmark = pytest.mark.xdist_group("publish")


@pytest.fixture(scope="module")
def manifest(split_dataset: Path) -> Path:
    return split_dataset / "manifest"


@pytest.fixture(scope="module")
def exports(manifest: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One export of each format, made once for this module (hf in shards of 1 MB)."""
    root = tmp_path_factory.mktemp("exports")
    out = {}
    for fmt in ("doppelgangers", "doppelgangers-plusplus", "hf", "ids"):
        extra = ("--shard-mb", "1") if fmt == "hf" else ()
        proc = cli("export", manifest, "--format", fmt, "--out", root / fmt, *extra)
        assert proc.returncode == 0, proc.stderr
        out[fmt] = root / fmt
    return out


def rows(folder: Path, s: str) -> int:
    return len(pd.read_parquet(folder / f"{s}.parquet"))


def test_croissant_validates_and_yields_every_manifest_row(
    manifest: Path, exports: dict[str, Path]
) -> None:
    import mlcroissant as mlc

    for folder, tables in ((manifest, manifest), *((e, e / "manifest") for e in exports.values())):
        dataset = mlc.Dataset(jsonld=folder / "croissant.json")  # raises on any error
        meta = dataset.metadata.to_json()
        assert "Doppelgangers" in meta["citeAs"] and meta["license"]
        for s in SETS:
            records = list(dataset.records(record_set=s))
            assert len(records) == rows(tables, s), (folder, s)
            if records:
                assert records[0][f"{s}/label"] in (0, 1)
        if (folder / "images").is_dir():  # a record's photo is reachable: its path is a file's
            photos = list(dataset.records(record_set="images"))
            paths = {str(r["images/path"].decode()) for r in photos}
            exported = pd.read_parquet(tables / "test.parquet")["file_a"]
            assert set(exported) <= paths and len(photos) == len(paths)
            assert photos[0]["images/image"].size[0] > 0  # decoded by mlcroissant
        if (folder / "data").is_dir() and folder != manifest:  # hf: the photos in the shards
            pairs = list(dataset.records(record_set="photos"))
            assert len(pairs) == sum(rows(tables, s) for s in SETS)
            assert pairs[0]["photos/img_a"].size[0] > 0 and pairs[0]["photos/img_b"].size[0] > 0
        for f in meta["distribution"]:  # the sha256 it states is the file's
            if f["@type"] == "cr:FileSet":
                continue
            digest = hashlib.sha256((folder / f["contentUrl"]).read_bytes()).hexdigest()
            assert f["sha256"] == digest
    validate = [
        sys.executable,
        "-m",
        "mlcroissant.scripts.validate",
        "--jsonld",
        str(manifest / "croissant.json"),
    ]
    proc = subprocess.run(validate, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_hf_export_loads_with_datasets_and_its_card_parses(
    manifest: Path, exports: dict[str, Path], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    import datasets
    from huggingface_hub import DatasetCard

    out = exports["hf"]
    warned: list[str] = []
    catch = logging.Handler(logging.WARNING)
    catch.emit = lambda record: warned.append(record.getMessage())  # type: ignore[method-assign]
    logging.getLogger("datasets").addHandler(catch)
    try:
        loaded = datasets.load_dataset(str(out), cache_dir=str(tmp_path / "cache"))
    finally:
        logging.getLogger("datasets").removeHandler(catch)
    assert warned == []  # the card's splits give name, num_examples and num_bytes
    nonempty = [s for s in SETS if rows(manifest, s)]
    assert sorted(loaded) == sorted(nonempty)
    credited = set(pd.read_csv(out / "credits.csv")["path"])
    for s in nonempty:
        want = pd.read_parquet(manifest / f"{s}.parquet").set_index("pair_id")
        split = loaded[s]
        assert len(split) == len(want)
        first = split[0]
        row = want.loc[first["pair_id"]]
        original = manifest / "data" / row["path_a"]
        with Image.open(original) as im:
            assert first["img_a"].size == im.size  # decoded, the very photo
        assert first["label"] == row["label"] and first["n_inliers"] == row["n_inliers"]
        paths = split.cast_column("img_a", datasets.Image(decode=False))["img_a"]
        assert {p["path"] for p in paths} <= credited  # every embedded photo is credited
    shards = sorted((out / "data").glob("*.parquet"))
    assert len(shards) > len(nonempty)  # 1 MB shards: the larger sets take several
    assert all(p.stat().st_size < (1 << 20) + (256 << 10) for p in shards)
    card = DatasetCard.load(out / "README.md")
    assert card.data.task_categories == ["image-classification"]
    assert card.data.license == ["cc0-1.0"] and card.data.size_categories == ["n<1K"]
    splits = {d["split"] for c in card.data.configs for d in c["data_files"]}
    assert splits == set(nonempty)


def test_doppelgangers_plusplus_loader_finds_every_file(
    manifest: Path, exports: dict[str, Path]
) -> None:
    """Join every row as its ``Doppelgangers`` dataset (trainon/teston ['dg']) does."""
    root = exports["doppelgangers-plusplus"]
    meta_to_image = {
        "train_pairs_megadepth.npy": "train_megadepth",
        "train_pairs_flip.npy": "train_set_flip",
        "train_pairs_noflip.npy": "train_set_noflip",
        "test_pairs.npy": "test_set",
    }
    opened = 0
    for metadata, folder in meta_to_image.items():
        for pair in np.load(os.path.join(root, "pairs_metadata", metadata), allow_pickle=True):
            assert "gif" not in pair[0] and "gif" not in pair[1]  # it would skip the row
            for p in pair[:2]:
                with Image.open(os.path.join(root, "doppelgangers", "images", folder, p)) as im:
                    im.load()
                opened += 1
            assert int(pair[2]) in (0, 1)
    train = pd.concat([pd.read_parquet(manifest / f"{s}.parquet") for s in ("train", "train_flip")])
    assert opened == 2 * (
        rows(manifest, "train")
        + len(train.drop_duplicates("pair_id"))
        + rows(manifest, "train_megadepth")
        + rows(manifest, "test")
    )


def test_plusplus_names_hide_gif_from_its_filter() -> None:
    from doppel_data.stages.export.official import _name

    name = _name("scenes/gifu_castle/images/a_gif.jpg", "commons:1", plusplus=True)
    assert "gif" not in name and name == "GIFu_castle/images/a_GIF.jpg"


def test_checksums_and_credits_checked_by_validate(
    exports: dict[str, Path], tmp_path: Path
) -> None:
    for fmt, out in exports.items():
        proc = cli("validate", "--export", out)
        assert proc.returncode == 0, (fmt, proc.stderr)
        sums = (out / "SHA256SUMS").read_text().splitlines()
        listed = {line.split("  ", 1)[1] for line in sums}
        assert {"credits.csv", "croissant.json", "manifest/test.parquet"} <= listed
    if shutil.which("sha256sum"):  # the format the tool reads
        check = subprocess.run(
            ["sha256sum", "-c", "--quiet", "SHA256SUMS"],
            cwd=exports["hf"],
            capture_output=True,
            text=True,
        )
        assert check.returncode == 0, check.stdout
    copy = tmp_path / "copy"
    shutil.copytree(exports["doppelgangers"], copy, symlinks=True)
    with (copy / "credits.csv").open() as f:
        credits = list(csv.DictReader(f))
    dropped = credits.pop(3)["path"]
    with (copy / "credits.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(credits[0]))
        writer.writeheader()
        writer.writerows(credits)
    proc = cli("validate", "--export", copy)
    assert proc.returncode == 1
    assert "credits.csv: its sha256 differs" in proc.stderr
    assert f"{dropped}: an exported image with no row in credits.csv" in proc.stderr
    # an export is someone else's folder: a listed path that leaves it is a problem, not read
    with (copy / "SHA256SUMS").open("a") as f:
        f.write(f"{'0' * 64}  ../../etc/passwd\n")
    proc = cli("validate", "--export", copy)
    assert proc.returncode == 1
    assert "'../../etc/passwd': paths must be relative, without '..'" in proc.stderr


def test_export_refuses_bad_targets_and_leaves_nothing_half_written(
    split_dataset: Path, exports: dict[str, Path], tmp_path: Path
) -> None:
    proc = cli(
        "export", split_dataset / "manifest", "--format", "hf", "--out", exports["doppelgangers"]
    )
    assert proc.returncode == 2 and "holds a --format doppelgangers export" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    proc = cli("export", split_dataset / "manifest", "--out", other)
    assert proc.returncode == 2 and "not a doppel-data export" in proc.stderr
    assert (other / "notes.txt").read_text() == "mine"
    # an image gone: refused before anything is written, for every format
    dataset = tmp_path / "dataset"
    shutil.copytree(split_dataset, dataset, symlinks=True)  # data/scenes links ../../scenes
    test = pd.read_parquet(dataset / "manifest" / "test.parquet")
    gone = (dataset / "manifest" / "data" / test["path_a"].iloc[0]).resolve()
    assert gone.is_relative_to(dataset.resolve())
    gone.unlink()
    for fmt in ("doppelgangers", "hf"):
        proc = cli("export", dataset / "manifest", "--format", fmt, "--out", tmp_path / fmt)
        assert proc.returncode == 2 and "missing, an image of scene" in proc.stderr, proc.stderr
        assert "Traceback" not in proc.stderr
        assert not (tmp_path / fmt).exists() or not any((tmp_path / fmt).iterdir())
        assert not list(tmp_path.glob(f".{fmt}.partial-*"))


def test_hf_packing_stops_on_an_image_gone_midway(split_dataset: Path, tmp_path: Path) -> None:
    """An image that vanishes after the check: one line, exit 2, no export left behind."""
    from doppel_data.publish.manifest import read_manifest
    from doppel_data.stages.export import hf

    df = read_manifest(split_dataset / "manifest", "test")
    df.loc[df.index[-1], "abs_path_b"] = str(tmp_path / "vanished.jpg")
    with pytest.raises(UsageError, match=r"vanished\.jpg: image missing while packing test"):
        list(hf._batches(df, "test", 1 << 20, (list(df["path_a"]), list(df["path_b"]))))


def test_export_reads_like_the_official_loader(synth_dataset: Path, tmp_path: Path) -> None:
    manifest = run_stage("split", split_config(synth_dataset), tmp_path / "m")
    out = run_stage("export", export.ExportConfig(manifest_dir=manifest), tmp_path / "export")
    train = pd.read_parquet(manifest / "train.parquet")
    flips = pd.read_parquet(manifest / "train_flip.parquet")
    sets = [("train_pairs_noflip", "train_set_noflip"), ("train_pairs_flip", "train_set_flip")]
    for name, folder in [*sets, ("test_pairs", "test_set")]:
        pairs_info = np.load(out / "pairs_metadata" / f"{name}.npy", allow_pickle=True)
        assert pairs_info.dtype == object and pairs_info.shape[1] == 4
        for idx in range(len(pairs_info)):
            name0, name1, label, num_matches = pairs_info[idx]  # the official loader's line
            for n in (name0, name1):
                assert Image.open(out / "images" / folder / n).size[0] > 0
            assert label in (0, 1) and int(num_matches) >= 0
            if "_flip" in name0 or "flip_" in name0 or "_flip" in name1 or "flip_" in name1:
                assert label == 0
    flip_rows = np.load(out / "pairs_metadata" / "train_pairs_flip.npy", allow_pickle=True)
    assert len(flip_rows) == len(pd.concat([train, flips]).drop_duplicates("pair_id"))
    assert len(
        np.load(out / "pairs_metadata" / "train_pairs_noflip.npy", allow_pickle=True)
    ) == len(train)


def test_export_credits_every_image_file(synth_dataset: Path, tmp_path: Path) -> None:
    manifest = run_stage("split", split_config(synth_dataset), tmp_path / "m")
    out = run_stage("export", export.ExportConfig(manifest_dir=manifest), tmp_path / "export")
    credits = pd.read_csv(out / "credits.csv", keep_default_na=False)
    files = sorted(str(p.relative_to(out)) for p in (out / "images").rglob("*.jpg"))
    assert sorted(credits["path"]) == files and credits["path"].is_unique
    images = pd.concat(
        pd.read_parquet(synth_dataset / "scenes" / s / "images.parquet") for s in ("ta", "tb", "te")
    ).set_index("sha1")
    for r in credits.itertuples(index=False):
        assert r.derived == ("/flip_images/" in r.path)  # a mirror says it was modified
        assert (r.source, r.license, r.author) == ("synth", "CC0", "doppel-data synth")
        assert r.sha1 in images.index  # the original's sha1, for a mirror too
    text = (out / "CREDITS.md").read_text()
    assert f"## CC0 ({len(credits)} files)" in text and "| CC0 | " in text
    assert text.count("(mirrored: modified from the original)") == credits["derived"].sum() > 0


def test_export_without_matches_says_what_to_run(split_dir: Path, tmp_path: Path) -> None:
    proc = cli("export", split_dir, "--matches", "colmap", "--out", tmp_path / "e")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "run doppel-data matches" in proc.stderr


def test_an_ids_release_names_every_photo_and_ships_none(
    manifest: Path, exports: dict[str, Path]
) -> None:
    from doppel_data.images.hashes import dhash

    out = exports["ids"]
    photos = pd.read_parquet(out / "images.parquet").set_index("path")
    used = set()
    for s in SETS:
        df = pd.read_parquet(out / "manifest" / f"{s}.parquet")
        assert (df["file_a"] == df["path_a"]).all() and (df["file_b"] == df["path_b"]).all()
        used |= set(df["path_a"]) | set(df["path_b"])
    assert used <= set(photos.index)
    mirrors = photos[photos["source"] == "mirror"]
    assert len(mirrors) > 0 and mirrors["mirror_of"].isin(photos.index).all()
    for path, row in photos.head(12).iterrows():
        file = manifest / "data" / path
        assert row["dhash"] == f"{dhash(file):016x}"
        assert row["file_sha1"] == hashlib.sha1(file.read_bytes()).hexdigest()
        if row["source"] == "synth":
            assert row["sha1"] == row["file_sha1"]  # a local photo: the copy's own sum
    shipped = [p for p in out.rglob("*") if p.suffix.lower() in (".jpg", ".jpeg", ".png")]
    assert shipped == []
    assert {"credits.csv", "CREDITS.md", "card.json", "croissant.json", "SHA256SUMS"} <= {
        p.name for p in out.iterdir()
    }
    assert "doppel-data hydrate" in (out / "README.md").read_text()
